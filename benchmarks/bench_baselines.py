"""Classic baselines through the odometry pipeline on real KITTI sweeps (00: 11 sweeps, 07: 5),
with `cv+mapping` (our scan-to-map back end, seeded by constant velocity): median ms per frame by
stage, points per second, peak memory, and each method's time as a ratio of KISS-ICP's from the
same run (the peer every LiDAR user knows).

    python benchmarks/bench_baselines.py [--threads 2]
"""

from __future__ import annotations

import numpy as np
from harness import PeakMemory, kitti_sweeps, machine_line, parse_args, print_table

from selfvoxelo.datasets import open_dataset
from selfvoxelo.odometry import OdometryPipeline, Runtime, make_method

METHODS = ("icp-po2po", "icp-po2pl", "gicp", "cv+mapping", "kiss-icp")
STAGES = ("voxelize", "features", "regression", "mapping")


def main() -> None:
    args = parse_args(__doc__, repeats=3, device=False)
    root = kitti_sweeps()
    for name in ("00", "07"):
        seq = open_dataset(root, name)
        cached = [seq[i] for i in range(len(seq))]  # time the methods, not the disk

        class InMemory:
            def __init__(self):
                self.name, self.poses, self.timestamps, self.lidar_to_camera = (
                    seq.name,
                    seq.poses,
                    seq.timestamps,
                    seq.lidar_to_camera,
                )

            def __len__(self):
                return len(cached)

            def __getitem__(self, i):
                return cached[i]

        rows, totals = [], {}
        for method in METHODS:
            medians, stages, peak = [], {}, 0.0
            for _ in range(args.repeats):
                with PeakMemory() as mem:
                    result = OdometryPipeline(
                        InMemory(), make_method(method, runtime=Runtime(threads=args.threads)), progress=False
                    ).run()
                peak = max(peak, mem.peak_mb)
                t = result.timer.summary("cpu", args.threads)
                medians.append(t["median_total_ms"])
                for k in STAGES:
                    stages.setdefault(k, []).append(t["ms_per_frame"][k])
            total = float(np.median(medians))
            totals[method] = total
            points = np.mean([len(c) for c in cached])
            rows.append([method, total, *(float(np.median(stages[k])) for k in STAGES), points / total * 1e3, peak])
        for row in rows:
            row.append(row[1] / totals["kiss-icp"])
        print_table(
            f"KITTI {name}, {len(cached)} sweeps of ~{np.mean([len(c) for c in cached]):.0f} points, "
            f"median of {args.repeats} runs ({machine_line()})",
            ["method", "ms/frame", *STAGES, "points/s", "peak MB", "x kiss-icp"],
            rows,
        )


if __name__ == "__main__":
    main()
