"""KITTI metric speed: the vectorised evaluator against a frame-by-frame reference loop written the
way the devkit's C++ is (the peer), on the ground truth and IMLS trajectories of KITTI 00-10.

    python benchmarks/bench_evaluation.py
"""

from __future__ import annotations

import numpy as np
from harness import SHARED_DATA, PeakMemory, machine_line, median_ms, print_table

from selfvoxelo.evaluation import segment_errors
from selfvoxelo.evaluation.kitti_metric import SEGMENT_LENGTHS, trajectory_distances
from selfvoxelo.geometry import read_kitti_poses


def devkit_loop(gt: np.ndarray, est: np.ndarray) -> float:
    """The devkit's calcSequenceErrors as nested loops (first frame, length, linear search)."""
    dist = trajectory_distances(gt)
    errors = []
    for first in range(0, len(gt), 10):
        for length in SEGMENT_LENGTHS:
            last = next(
                (i for i in range(first, len(gt)) if dist[i] > np.float32(dist[first] + np.float32(length))), -1
            )
            if last == -1:
                continue
            e = np.linalg.inv(np.linalg.inv(est[first]) @ est[last]) @ (np.linalg.inv(gt[first]) @ gt[last])
            errors.append(np.linalg.norm(e[:3, 3]) / length)
    return float(np.mean(errors))


def main() -> None:
    gt_dir, est_dir = SHARED_DATA / "kitti_poses", SHARED_DATA / "reference_results" / "IMLS"
    if not gt_dir.is_dir():
        print(f"skipped: {gt_dir} not found")
        return
    rows = []
    for seq in ("00", "05", "08"):
        gt, est = read_kitti_poses(gt_dir / f"{seq}.txt"), read_kitti_poses(est_dir / f"{seq}.txt")
        with PeakMemory() as mem:
            ms, _ = median_ms(lambda: segment_errors(gt, est), repeats=7)
        peer_ms, _ = median_ms(lambda: devkit_loop(gt, est), repeats=1, warmup=0)
        segments = len(segment_errors(gt, est))
        rows.append([seq, len(gt), segments, ms, segments / ms * 1e3, mem.peak_mb, peer_ms, peer_ms / ms])
    print_table(
        f"KITTI metric, IMLS trajectories ({machine_line()})",
        ["seq", "frames", "segments", "ms (median of 7)", "segments/s", "peak MB", "loop ms", "speed-up"],
        rows,
    )


if __name__ == "__main__":
    main()
