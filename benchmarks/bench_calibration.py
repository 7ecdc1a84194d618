"""How hard the simulator is, against what classic methods score on real KITTI.

    python benchmarks/bench_calibration.py [--scale 0.05] [--out results/calibration] [--suite-only]

A suite of simulated sequences shaped like KITTI 00-10 (the same kinds of road and, times
`--scale`, the same lengths, started at rest, on the move or in a turn as each KITTI sequence
starts), each with its own seed, is written as KITTI ships its sweeps: recorded on the move and
compensated for the motion (KITTI used its GPS/IMU), with per-laser errors, rough surfaces,
moving foliage, mixed returns and KITTI's vertical-angle error; every method reads it with
KISS-ICP's vertical correction, as KISS-ICP reads KITTI. KISS-ICP, GICP and point-to-plane ICP
(scan to scan from the identity, as the paper's Table 1) and the scan-to-map back end are scored
(devkit t_rel and r_rel pooled over every segment of the suite) beside their published KITTI
figures. Ablation rows then turn one effect off at a time (and one row uses raw, skewed sweeps)
and show what each costs KISS-ICP. Real-sweep statistics (range, a range histogram, how far a
ring's elevations spread, the share above the ground, how often the open ground returns a beam,
and scan-to-scan residuals) compare the real sweeps in ../shared/data with simulated ones where
the data is there. A real method's published trajectories (IMLS-SLAM) are scored over the same
frames of the real sequences, since the suite's short sequences hold fewer and shorter segments.
`--suite-only` writes the KITTI-like suite to OUT/KITTI-like and stops, for
other commands to read (`selfvoxelo benchmark --layout paper`).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import small_gicp
from harness import REPO, SHARED_DATA, print_table

from selfvoxelo.datasets import open_dataset
from selfvoxelo.datasets.kitti import KISS_ICP_VERTICAL_CORRECTION_DEG
from selfvoxelo.evaluation import SEGMENT_LENGTHS, SegmentErrors, segment_errors
from selfvoxelo.geometry.pose_files import read_kitti_poses
from selfvoxelo.odometry import make_method
from selfvoxelo.odometry.pipeline import OdometryPipeline
from selfvoxelo.simulation import SensorConfig, SimulationConfig, write_sequence

# KITTI 00-10: sweeps, the kind of road (profiles here: urban, suburban, highway, mixed), and how
# it starts: its ground truth's first step as a speed, m/s, and as a turn, deg/s. 07, 09 and 10
# pull away; 06 starts at 12.0 m/s, past the top speed of this urban town's streets. 01 starts on
# a ramp at 26 deg/s; the simulated highway, which turns at 2.5 m/s^2 at most, is asked for 10
# (its junctions' turns reach 12-14 deg/s at 10 m/s). The others start within 3 deg/s of straight.
KITTI_SUITE = {
    "00": (4541, "urban", 8.6, 0.0),
    "01": (1101, "highway", 10.0, 10.0),
    "02": (4661, "mixed", 15.3, 0.0),
    "03": (801, "suburban", 9.6, 0.0),
    "04": (271, "suburban", 13.1, 0.0),
    "05": (2761, "urban", 5.7, 0.0),
    "06": (1101, "urban", 11.0, 0.0),
    "07": (1101, "urban", 0.9, 0.0),
    "08": (4071, "mixed", 8.3, 0.0),
    "09": (1591, "suburban", 2.9, 0.0),
    "10": (1201, "suburban", 1.3, 0.0),
}
SEED = 700  # sequence NN of the suite is seed SEED + NN: no town seen in training or tuning
# published KITTI figures, t_rel %: KISS-ICP on 00-10 (Vizzo et al., RA-L 2023); the paper's Table 1 on 07-10
PAPER_SEQUENCES = ("07", "08", "09", "10")
PUBLISHED = {"kiss-icp": 0.50, "gicp": 1.38, "icp-po2pl": 4.01, "icp-po2po": 7.76, "cv+mapping": None}
METHODS = ("kiss-icp", "gicp", "icp-po2pl", "cv+mapping")
KITTI_LIKE = SensorConfig.kitti_like()
ABLATIONS = {
    "KITTI-like": {},
    "no intrinsics": {"intrinsics": False},
    "no laser offsets": {"laser_offsets": False},
    "no rough surfaces": {"rough_surfaces": False},
    "no noisy foliage": {"noisy_foliage": False},
    "no mixed returns": {"mixed_returns": False},
    "no vertical error": {"vertical_error_deg": 0.0},
    "raw sweeps (deskewed)": {"compensated": False},
    "never skewed": {"distortion": False},
    "ideal sensor": dataclasses.asdict(SensorConfig.ideal()),
}


def suite_sweeps(frames: int, scale: float) -> int:
    """Sweeps of a suite sequence: `scale` of its KITTI namesake's, 60 at least."""
    return max(int(round(frames * scale)), 60)


def make_suite(root: Path, sensor: SensorConfig, scale: float) -> list[str]:
    names = []
    for name, (frames, profile, speed, turn) in KITTI_SUITE.items():
        config = SimulationConfig(profile=profile, sensor=sensor, start_speed=speed, start_turn=turn)
        write_sequence(root, name, suite_sweeps(frames, scale), SEED + int(name), config, overwrite=True)
        names.append(name)
    return names


@dataclasses.dataclass
class Score:
    """One method over the suite: each sequence's segment errors, and ms a frame."""

    by_sequence: dict[str, SegmentErrors]
    ms: float

    def pooled(self, names: tuple[str, ...] | None = None) -> dict:
        """Devkit t_rel % and r_rel deg/100 m pooled over the segments of these sequences (every
        one by default; the paper's Table 1 pools 07-10)."""
        names = tuple(self.by_sequence) if names is None else names
        return SegmentErrors.concatenate([self.by_sequence[n] for n in names if n in self.by_sequence]).summary()


def score(root: Path, names: list[str], method: str, correction: float) -> Score:
    """`method` run over the suite."""
    by_sequence, frames, seconds = {}, 0, 0.0
    for name in names:
        sequence = open_dataset(root, name, vertical_correction_deg=correction)
        started = time.perf_counter()
        result = OdometryPipeline(sequence, make_method(method), progress=False).run()
        seconds += time.perf_counter() - started
        frames += len(result.poses)
        by_sequence[name] = segment_errors(result.ground_truth, result.poses)
    return Score(by_sequence, 1e3 * seconds / frames)


# z of the sensor frame above which a point is off the ground: 0.43 m above a flat road under a
# sensor 1.73 m up. The ground pulls a scan-to-scan fit to the identity; the rest pins the motion.
ABOVE_GROUND_Z_M = -1.3


def split_rings(points: np.ndarray) -> list[np.ndarray]:
    """A sweep's [N, 3] points, one array a laser: rings split where the file's azimuth wraps."""
    azimuth = np.degrees(np.arctan2(points[:, 1], points[:, 0])) % 360
    return np.split(points[:, :3], np.flatnonzero(np.diff(azimuth) < -90) + 1)


def elevation_deg(points: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1])))


def sweep_statistics(points: np.ndarray) -> list[float]:
    """Median range, share beyond 40 m, how far a ring's elevations spread (the median over rings,
    `split_rings`, of the median absolute deviation, deg), and the share of points above the
    ground (`ABOVE_GROUND_Z_M`)."""
    r = np.linalg.norm(points[:, :3], axis=1)
    rings = [elevation_deg(ring) for ring in split_rings(points)]
    spread = [np.median(np.abs(e - np.median(e))) for e in rings if len(e) > 100]
    above = float((points[:, 2] > ABOVE_GROUND_Z_M).mean())
    return [float(np.median(r)), float((r > 40).mean()), float(np.median(spread)), above]


RANGE_BINS_M = (0.0, 5.0, 10.0, 20.0, 40.0, 80.0, np.inf)


def range_shares(points: np.ndarray) -> list[float]:
    """Share of a sweep's points in each range bin of `RANGE_BINS_M` (a coarse range histogram)."""
    counts, _ = np.histogram(np.linalg.norm(points[:, :3], axis=1), bins=RANGE_BINS_M)
    return (counts / counts.sum()).tolist()


FLAT_GROUND_BINS_M = (10.0, 20.0, 30.0, 40.0, 50.0, 70.0, 100.0)


def ground_return_rates(points: np.ndarray, columns: int = KITTI_LIKE.columns) -> list[float]:
    """How often the open ground returns a beam, by how far away it is: for each downward laser
    (`split_rings`), the share of its beams not stopped above the ground (`ABOVE_GROUND_Z_M`) that
    come back from the ground, binned by the distance at which the laser meets a flat ground under
    a KITTI-like sensor (`FLAT_GROUND_BINS_M`); the mean per bin."""
    rates = [[] for _ in FLAT_GROUND_BINS_M[1:]]
    for ring in split_rings(points):
        if len(ring) < 200:
            continue
        elevation = np.radians(np.median(elevation_deg(ring)))
        if elevation >= 0:
            continue
        reach = KITTI_LIKE.mount_height / np.tan(-elevation)
        ground = int((ring[:, 2] <= ABOVE_GROUND_Z_M).sum())
        k = np.searchsorted(FLAT_GROUND_BINS_M, reach) - 1
        if 0 <= k < len(rates):
            rates[k].append(ground / max(columns - (len(ring) - ground), 1))
    return [float(np.mean(r)) if r else float("nan") for r in rates]


def pair_residual_mm(previous: np.ndarray, current: np.ndarray) -> float:
    """Median point-to-plane distance, mm, of a sweep to the one before once point-to-plane ICP has
    aligned them: how thick the sensor draws a surface, with no ground truth read."""
    target, source = (small_gicp.voxelgrid_sampling(p[:, :3].astype(np.float64), 0.25) for p in (previous, current))
    tree = small_gicp.KdTree(target)
    small_gicp.estimate_normals(target, tree, 20)
    fit = small_gicp.align(target, source, tree, registration_type="PLANE_ICP", max_correspondence_distance=1.0)
    T = np.asarray(fit.T_target_source)
    moved = source.points()[:, :3] @ T[:3, :3].T + T[:3, 3]
    index, squared = (np.asarray(a) for a in tree.batch_nearest_neighbor_search(moved))
    near = squared < 0.5**2
    offsets = moved[near] - target.points()[index[near], :3]
    distances = np.abs(np.einsum("ij,ij->i", offsets, target.normals()[index[near], :3]))
    return 1e3 * float(np.median(distances))


def real_statistics(sim_root: Path) -> None:
    real = SHARED_DATA / "kitti_sweeps"
    if not real.is_dir():
        print("(no real KITTI sweeps: the real-sweep statistics are skipped)")
        return
    rows, histogram, ground, residuals = [], [], [], []
    sources = (
        ("real KITTI 00", real, "00"),
        ("real KITTI 07", real, "07"),
        ("simulated 00", sim_root, "00"),
        ("simulated 01 (highway)", sim_root, "01"),
    )
    for label, root, name in sources:
        sequence = open_dataset(root, name)
        sweeps = [sequence[i] for i in np.linspace(0, len(sequence) - 1, 5).astype(int)]
        rows.append([label, *np.mean([sweep_statistics(p) for p in sweeps], axis=0).tolist()])
        histogram.append([label, *np.mean([range_shares(p) for p in sweeps], axis=0).tolist()])
        ground.append([label, *np.nanmean([ground_return_rates(p) for p in sweeps], axis=0).tolist()])
        first = [sequence[i] for i in range(min(len(sequence), 5))]
        pairs = list(zip(first, first[1:]))
        residuals.append([label, float(np.median([pair_residual_mm(a, b) for a, b in pairs])), len(pairs)])
    columns = ["sweeps", "median range m", "share > 40 m", "ring elevation spread deg", "share above ground"]
    print_table("sweep statistics (means of 5 sweeps across each sequence)", columns, rows)
    bins = [f"{a:g}-{b:g} m" for a, b in zip(RANGE_BINS_M[:-1], RANGE_BINS_M[1:])]
    print_table("share of points by range (means of the same sweeps)", ["sweeps", *bins], histogram)
    bins = [f"{a:g}-{b:g} m" for a, b in zip(FLAT_GROUND_BINS_M[:-1], FLAT_GROUND_BINS_M[1:])]
    title = "share of open-ground beams returned, by where the laser meets flat ground (the same sweeps)"
    print_table(title, ["sweeps", *bins], ground)
    columns = ["sweeps", "median point-to-plane residual mm", "pairs"]
    print_table("scan-to-scan residual after point-to-plane ICP (first consecutive pairs)", columns, residuals)


def real_reference(scale: float) -> list[tuple[str, Score]]:
    """A real method's figures over the frames the suite covers: IMLS-SLAM's published KITTI
    trajectories (../shared/data/reference_results) scored on the first `suite_sweeps` frames of
    each sequence, and on whole sequences. The suite's figures read against the first row: fewer,
    shorter segments, near each sequence's start."""
    poses, reference = SHARED_DATA / "kitti_poses", SHARED_DATA / "reference_results" / "IMLS"
    if not all((d / f"{n}.txt").is_file() for d in (poses, reference) for n in KITTI_SUITE):
        print("(no IMLS reference trajectories: the real reference is skipped)")
        return []
    rows = []
    for label, part in ((f"first {scale:g} of each", True), ("whole sequences", False)):
        by_sequence = {}
        for name, (frames, *_) in KITTI_SUITE.items():
            gt, est = read_kitti_poses(poses / f"{name}.txt"), read_kitti_poses(reference / f"{name}.txt")
            n = suite_sweeps(frames, scale) if part else len(gt)
            by_sequence[name] = segment_errors(gt[:n], est[:n])
        rows.append((f"IMLS-SLAM on real KITTI, {label}", Score(by_sequence, float("nan"))))
    return rows


def by_length_row(label: str, s: Score) -> list:
    lengths = SegmentErrors.concatenate(list(s.by_sequence.values())).by_length()
    return [label] + [lengths[L]["t_rel"] if L in lengths else float("nan") for L in SEGMENT_LENGTHS]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", type=float, default=0.05, help="share of each KITTI sequence's length")
    parser.add_argument("--out", type=Path, default=REPO / "results" / "calibration")
    parser.add_argument("--ablations", nargs="*", default=list(ABLATIONS), help="rows of the ablation table")
    parser.add_argument("--suite-only", action="store_true", help="write the KITTI-like suite, score nothing")
    args = parser.parse_args()
    if args.suite_only:
        make_suite(args.out / "KITTI-like", KITTI_LIKE, args.scale)
        return

    rows, ablation_rows, sequence_rows, length_rows = [], [], [], []
    for label in args.ablations:
        sensor = dataclasses.replace(KITTI_LIKE, **ABLATIONS[label])
        root = args.out / label.replace(" ", "_").replace("(", "").replace(")", "")
        names = make_suite(root, sensor, args.scale)
        correction = KISS_ICP_VERTICAL_CORRECTION_DEG if sensor.vertical_error_deg else 0.0
        methods = METHODS if label == "KITTI-like" else ("kiss-icp",)
        for method in methods:
            s = score(root, names, method, correction)
            suite = s.pooled()
            t_rel, r_rel = suite["t_rel"], suite["r_rel"]
            if label == "KITTI-like":
                published = PUBLISHED[method]
                rows.append([method, t_rel, r_rel, s.pooled(PAPER_SEQUENCES)["t_rel"], s.ms, published or "-"])
                sequence_rows.append([method] + [s.pooled((n,))["t_rel"] for n in names])
                length_rows.append(by_length_row(method, s))
            else:
                ablation_rows.append([label, t_rel, r_rel])
            print(f"{label}: {method} t_rel {t_rel:.3f} % r_rel {r_rel:.3f} deg/100 m", flush=True)
        if label == "KITTI-like":
            ablation_rows.append([label, rows[0][1], rows[0][2]])
            real_statistics(root)
    frames = sum(suite_sweeps(n, args.scale) for n, *_ in KITTI_SUITE.values())
    print(f"\nsuite: KITTI 00-10 kinds at scale {args.scale} ({frames} sweeps), seeds {SEED}+NN")
    if rows:
        print_table(
            "KITTI-like suite (pooled devkit figures)",
            ["method", "t_rel %", "r_rel deg/100m", "t_rel % 07-10", "ms/frame", "published KITTI t_rel %"],
            rows,
        )
        print_table("t_rel % per sequence (nan: shorter than 100 m)", ["method", *KITTI_SUITE], sequence_rows)
    reference = real_reference(args.scale)
    if reference:
        title = "a real method over the frames the suite covers (the suite's figures read against the first row)"
        columns = ["trajectory", "t_rel %", "r_rel deg/100m", "t_rel % 07-10", "segments"]
        pooled = [(label, s.pooled(), s.pooled(PAPER_SEQUENCES)) for label, s in reference]
        table = [[label, p["t_rel"], p["r_rel"], p710["t_rel"], p["segments"]] for label, p, p710 in pooled]
        print_table(title, columns, table)
        length_rows += [by_length_row(label, s) for label, s in reference]
    if length_rows:
        title = "t_rel % by segment length, pooled over 00-10 (nan: no segment that long)"
        print_table(title, ["trajectory", *(f"{L:g} m" for L in SEGMENT_LENGTHS)], length_rows)
    print_table("what each effect costs KISS-ICP", ["sensor", "t_rel %", "r_rel deg/100m"], ablation_rows)


if __name__ == "__main__":
    main()
