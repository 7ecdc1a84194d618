"""Benchmark of the simulated HDL-64E: sweeps per second and milliseconds per stage, end to end
(world update, ray casting, agents, returns = texture + detection + noise, writing the KITTI files),
the ray-casting peer (trimesh's own first-hit query on the same scene and beams), memory over a
long drive, and how the sweeps compare with real KITTI ones.

    PYTHONPATH=src python benchmarks/bench_simulation.py [--frames 150] [--long 1500] [--profiles urban highway]

Stage times are medians over the sweeps of a run (the first sweeps, which build the world, are in
the end-to-end rate and in `world` but not in the medians of the others).
"""

from __future__ import annotations

import argparse
import glob
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from selfvoxelo.datasets import open_dataset  # noqa: E402
from selfvoxelo.simulation import SequenceSimulator, SimulationConfig, write_sequence  # noqa: E402
from selfvoxelo.simulation.primitives import to_trimesh  # noqa: E402
from selfvoxelo.simulation.ray_caster import THREADS  # noqa: E402

STAGES = ("world", "raycast", "agents", "returns", "write")
KITTI = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_sweeps"


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def range_row(points: np.ndarray) -> tuple[float, ...]:
    r = np.linalg.norm(points[:, :3], axis=1)
    return len(points), float(np.median(r)), float((r > 40).mean()), float((r < 10).mean()), float(points[:, 3].mean())


def throughput(profiles: list[str], frames: int, seed: int) -> dict[str, np.ndarray]:
    print(f"\n## End to end: {frames} sweeps a profile, default sensor, written to disk ({THREADS} ray-casting threads)\n")
    print("| profile | sweeps/s, 2 in flight | sweeps/s, 1 at a time | points/sweep | Mpoints/s | "
          + " | ".join(f"{s} ms" for s in STAGES) + " | total ms | peak RSS MB |")
    print("|---|---:|---:|---:|---:|" + "---:|" * len(STAGES) + "---:|---:|")
    sweeps = {}
    with tempfile.TemporaryDirectory() as tmp:
        for profile in profiles:
            config = SimulationConfig(profile=profile)
            piped = write_sequence(Path(tmp) / profile, "00", frames, seed, config, workers=2)
            serial = write_sequence(Path(tmp) / profile, "00", frames, seed, config, workers=1, overwrite=True)
            records = serial.sweep_stages[3:]  # steady state
            per_stage = {s: 1e3 * np.median([r.get(s, 0.0) for r in records]) for s in STAGES}
            per_stage["world"] = 1e3 * np.mean([r.get("world", 0.0) for r in serial.sweep_stages])  # amortised
            total = sum(per_stage.values())
            print(f"| {profile} | {frames / piped.seconds:.1f} | {frames / serial.seconds:.1f} | {piped.mean_points:.0f} | "
                  f"{piped.mean_points * frames / piped.seconds / 1e6:.2f} | "
                  + " | ".join(f"{per_stage[s]:.1f}" for s in STAGES)
                  + f" | {total:.1f} | {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} |")
            seq = open_dataset(Path(tmp) / profile, "00")
            sweeps[profile] = [seq[i] for i in np.linspace(frames // 3, frames - 1, 3).astype(int)]
    print("\n(sweeps/s: whole runs, world set-up included; stage ms from the 1-at-a-time run: world is the mean per "
          "sweep, tile builds and scene rebuilds included, the others medians)")
    return sweeps


def peer(seed: int, repeats: int = 5) -> None:
    """Our cast (embreex first hit on THREADS threads + float64 plane distance) against
    trimesh's intersects_location(multiple_hits=False) (embreex too, one thread), same scene and beams."""
    sim = SequenceSimulator(seed, 0, 200, SimulationConfig(profile="urban"))
    sim.sweep(150)
    scene, pose = sim.world.scene, sim.world_poses[150]
    local = sim.sensor.directions(sim.sensor.azimuths(0.0))
    directions = local @ pose[:3, :3].T
    origins = np.broadcast_to(pose[:3, 3], directions.shape).copy()
    mesh = to_trimesh(scene.part)
    mesh.ray.intersects_first(origins[:1], directions[:1])  # build its BVH outside the timing
    ours, theirs = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        distance, _, _ = scene.cast(origins, directions)
        ours.append(time.perf_counter() - t)
        t = time.perf_counter()
        locations, index_ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=False)
        theirs.append(time.perf_counter() - t)
    reference = np.full(len(directions), np.inf)
    reference[index_ray] = np.linalg.norm(locations - origins[index_ray], axis=1)
    agree = np.isfinite(distance) == np.isfinite(reference)
    both = np.isfinite(distance) & np.isfinite(reference)
    print(f"\n## Ray casting: {len(directions)} beams against {scene.triangle_count} triangles (urban, sweep 150)\n")
    print("| caster | median ms | Mrays/s | ratio to peer |")
    print("|---|---:|---:|---:|")
    a, b = 1e3 * np.median(ours), 1e3 * np.median(theirs)
    print(f"| selfvoxelo RayScene.cast ({THREADS} threads) | {a:.1f} | {len(directions) / a / 1e3:.2f} | {b / a:.2f}x faster |")
    print(f"| peer: trimesh intersects_location, first hit | {b:.1f} | {len(directions) / b / 1e3:.2f} | 1.00 |")
    differ = (np.abs(distance[both] - reference[both]) > 0.01).sum()
    print(f"\nsame hit/miss on {agree.mean():.4%} of beams; distances differ by more than 1 cm on {differ} beams of "
          f"{both.sum()} (edge hits that float32 rounding gives to the neighbouring surface)")


def memory(seed: int, frames: int) -> None:
    print(f"\n## Memory over a long drive: urban, default sensor, {frames} sweeps ({frames / 10:.0f} s)\n")
    print("| sweep | metres driven | RSS MB | tiles held | scene rebuilds | tiles built |")
    print("|---:|---:|---:|---:|---:|---:|")
    sim = SequenceSimulator(seed, 1, frames, SimulationConfig(profile="urban"))
    checkpoints = set(np.linspace(0, frames - 1, 6).astype(int))
    for k in range(frames):
        sim.sweep(k)
        if k in checkpoints:
            driven = np.linalg.norm(np.diff(sim.poses[:k + 1, :3, 3], axis=0), axis=1).sum()
            print(f"| {k} | {driven:.0f} | {rss_mb():.0f} | {len(sim.world.tiles)} | {sim.world.rebuilds} | {sim.world.tiles_built} |")


def realism(sweeps: dict[str, list[np.ndarray]]) -> None:
    print("\n## Sweeps against real KITTI (mean over sweeps)\n")
    print("| data | sweeps | points/sweep | median range m | share > 40 m | share < 10 m | mean reflectance |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    rows = []
    for seq in ("00", "07"):
        files = sorted(glob.glob(str(KITTI / "sequences" / seq / "velodyne" / "*.bin")))
        if files:
            rows.append((f"KITTI {seq} (real)", [np.fromfile(f, np.float32).reshape(-1, 4) for f in files]))
    rows += [(f"simulated {name}", points) for name, points in sweeps.items()]
    for name, clouds in rows:
        stats = np.mean([range_row(p) for p in clouds], axis=0)
        print(f"| {name} | {len(clouds)} | {stats[0]:.0f} | {stats[1]:.2f} | {stats[2]:.3f} | {stats[3]:.3f} | {stats[4]:.3f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--long", type=int, default=1500, help="sweeps of the memory run (0: skip)")
    parser.add_argument("--profiles", nargs="+", default=["urban", "suburban", "highway", "mixed"])
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    print(f"# bench_simulation: {os.cpu_count()} cores; timings on a shared machine are noisy")
    sweeps = throughput(args.profiles, args.frames, args.seed)
    peer(args.seed)
    realism(sweeps)
    if args.long:
        memory(args.seed, args.long)


if __name__ == "__main__":
    main()
