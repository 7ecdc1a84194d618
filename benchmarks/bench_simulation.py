"""The simulated HDL-64E: sweeps per second end to end (world, ray casting, agents, returns =
windows + detection + noise + reflectance, writing the KITTI files), ms per stage, peak memory;
the ray-casting peer (trimesh's own first-hit query on the same scene and beams); memory over a
long drive; and how the sweeps compare with real KITTI sweeps.

    python benchmarks/bench_simulation.py [--frames 150] [--long 1500] [--profiles urban highway] [--without EFFECT]

Sweeps/s are whole runs (the world's first tiles included), once with two sweeps in flight (the
default of `selfvoxelo simulate`) and once one at a time; stage ms come from the one-at-a-time
run, medians over its sweeps, except `world`, the mean per sweep (tile builds and scene rebuilds
happen every few seconds of driving). `CPU ms` is the process's CPU time a sweep over all its
threads in the two-in-flight run: on 2 cores it can be at most twice the wall time, and a thread
that spins (as OpenBLAS's workers do after a large NumPy matrix product) shows up there.
"""

from __future__ import annotations

import argparse
import glob
import tempfile
import time
from pathlib import Path

import numpy as np
from harness import SHARED_DATA, PeakMemory, machine_line, median_ms, print_table

from selfvoxelo.datasets import open_dataset
from selfvoxelo.simulation import SensorConfig, SequenceSimulator, SimulationConfig, write_sequence
from selfvoxelo.simulation.primitives import to_trimesh
from selfvoxelo.simulation.ray_caster import THREADS

STAGES = ("world", "raycast", "agents", "returns", "write")


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS:"))


def throughput(profiles: list[str], frames: int, seed: int, without: list[str] = ()) -> dict[str, list[np.ndarray]]:
    """The end-to-end table; each effect in `without` adds a row per profile with it turned off."""
    rows, sweeps = [], {}
    variants = [("", {})] + [(f" without {effect}", {effect: False}) for effect in without]
    with tempfile.TemporaryDirectory() as tmp:
        # the first run in a process pays one-time costs (imports, allocator growth): not in any row
        write_sequence(Path(tmp) / "warm-up", "00", 10, seed, SimulationConfig(profile=profiles[0]))
        for profile, (label, off) in ((p, v) for p in profiles for v in variants):
            config = SimulationConfig(profile=profile, sensor=SensorConfig(**off))
            folder = Path(tmp) / (profile + label).replace(" ", "_")
            cpu = time.process_time()
            with PeakMemory() as mem:
                piped = write_sequence(folder, "00", frames, seed, config, workers=2)
            cpu_ms = 1e3 * (time.process_time() - cpu) / frames  # all threads: spinning ones show here
            serial = write_sequence(folder, "00", frames, seed, config, workers=1, overwrite=True)
            records = serial.sweep_stages[3:]
            stage = {s: 1e3 * float(np.median([r.get(s, 0.0) for r in records])) for s in STAGES}
            stage["world"] = 1e3 * float(np.mean([r.get("world", 0.0) for r in serial.sweep_stages]))
            rows.append(
                [
                    profile + label,
                    frames / piped.seconds,
                    frames / serial.seconds,
                    int(piped.mean_points),
                    piped.mean_points * frames / piped.seconds / 1e6,
                    *(stage[s] for s in STAGES),
                    sum(stage.values()),
                    cpu_ms,
                    mem.peak_mb,
                ]
            )
            if not label:
                seq = open_dataset(folder, "00")
                sweeps[profile] = [seq[i] for i in np.linspace(frames // 3, frames - 1, 3).astype(int)]
    print_table(
        f"End to end: {frames} sweeps a profile, default sensor, written to disk, {THREADS} ray-casting threads "
        f"({machine_line()})",
        [
            "profile",
            "sweeps/s 2 in flight",
            "sweeps/s 1 at a time",
            "points/sweep",
            "Mpoints/s",
            *(f"{s} ms" for s in STAGES),
            "total ms",
            "CPU ms 2 in flight",
            "peak MB",
        ],
        rows,
    )
    return sweeps


def peer(seed: int) -> None:
    """Our cast (embreex, THREADS threads, Embree's own distances) against trimesh's
    intersects_location(multiple_hits=False) (embreex too, one thread, float64 plane distances)."""
    sim = SequenceSimulator(seed, 0, 200, SimulationConfig(profile="urban"))
    sim.sweep(150)
    scene, pose = sim.world.scene, sim.world_poses[150]
    directions = sim.sensor.directions(sim.sensor.azimuths(0.0)) @ pose[:3, :3].T
    origins = np.broadcast_to(pose[:3, 3], directions.shape).copy()
    mesh = to_trimesh(scene.part)
    mesh.ray.intersects_first(origins[:1], directions[:1])  # its BVH is built outside the timing
    ours, _ = median_ms(lambda: scene.cast(origins, directions))
    theirs, _ = median_ms(lambda: mesh.ray.intersects_location(origins, directions, multiple_hits=False))
    distance, _, _ = scene.cast(origins, directions)
    locations, index_ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=False)
    reference = np.full(len(directions), np.inf)
    reference[index_ray] = np.linalg.norm(locations - origins[index_ray], axis=1)
    both = np.isfinite(distance) & np.isfinite(reference)
    differ = int((np.abs(distance[both] - reference[both]) > 0.01).sum())
    rays = len(directions)
    print_table(
        f"Ray casting: {rays} beams against {scene.triangle_count} triangles (urban, sweep 150), median of 5",
        ["caster", "ms", "Mrays/s", "x peer"],
        [
            [f"RayScene.cast, {THREADS} threads", ours, rays / ours / 1e3, ours / theirs],
            ["peer: trimesh intersects_location", theirs, rays / theirs / 1e3, 1.0],
        ],
    )
    agree = (np.isfinite(distance) == np.isfinite(reference)).mean()
    print(
        f"same hit or miss on {agree:.4%} of beams; distances differ by more than 1 cm on {differ} of {both.sum()} "
        "(edge hits that float32 rounding gives to the neighbouring surface)\n"
    )


def memory(seed: int, frames: int) -> None:
    sim = SequenceSimulator(seed, 1, frames, SimulationConfig(profile="urban"))
    checkpoints = set(np.linspace(0, frames - 1, 6).astype(int))
    rows, start = [], time.perf_counter()
    for k, _ in enumerate(sim.sweeps()):
        if k in checkpoints:
            driven = np.linalg.norm(np.diff(sim.poses[: k + 1, :3, 3], axis=0), axis=1).sum()
            rows.append(
                [
                    k,
                    float(driven),
                    rss_mb(),
                    len(sim.world.tiles),
                    sim.world.rebuilds,
                    sim.world.tiles_built,
                    (k + 1) / (time.perf_counter() - start),
                ]
            )
    print_table(
        f"Memory over a long drive: urban, default sensor, {frames} sweeps, rendered and dropped",
        ["sweep", "metres driven", "RSS MB", "tiles held", "scene rebuilds", "tiles built", "sweeps/s so far"],
        rows,
    )


def realism(sweeps: dict[str, list[np.ndarray]]) -> None:
    def stats(points):
        r = np.linalg.norm(points[:, :3], axis=1)
        return len(points), np.median(r), (r > 40).mean(), (r < 10).mean(), points[:, 3].mean()

    sets = []
    for seq in ("00", "07"):
        files = sorted(glob.glob(str(SHARED_DATA / "kitti_sweeps" / "sequences" / seq / "velodyne" / "*.bin")))
        if files:
            sets.append((f"KITTI {seq} (real)", [np.fromfile(f, np.float32).reshape(-1, 4) for f in files]))
    sets += [(f"simulated {name}", clouds) for name, clouds in sweeps.items()]
    means = [np.mean([stats(p) for p in clouds], axis=0) for _, clouds in sets]
    rows = [[name, len(clouds), int(m[0]), *(float(x) for x in m[1:])] for (name, clouds), m in zip(sets, means)]
    print_table(
        "Sweeps against real KITTI (means over sweeps)",
        ["data", "sweeps", "points/sweep", "median range m", "share > 40 m", "share < 10 m", "reflectance"],
        rows,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--long", type=int, default=1500, help="sweeps of the memory run (0: skip it)")
    parser.add_argument("--profiles", nargs="+", default=["urban", "suburban", "highway", "mixed"])
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument(
        "--without", nargs="+", default=[], choices=SensorConfig.EFFECTS, help="a row per profile with the effect off"
    )
    args = parser.parse_args()
    sweeps = throughput(args.profiles, args.frames, args.seed, args.without)
    peer(args.seed)
    realism(sweeps)
    if args.long:
        memory(args.seed, args.long)


if __name__ == "__main__":
    main()
