"""Does a ground truth agree with itself where the car passes the same spot again?

A road has one height at one spot. Where a trajectory comes back within `--radius` of a place it
passed at least `--min-gap` frames before, the heights it gives the car there should agree. This
prints, per poses file, how many such revisits it has and how far apart the two heights are. No
method is scored: it reads a reference (KITTI's ground truth, or an estimate) on its own.

    python research/ground_truth_revisits.py ../shared/data/kitti_poses/*.txt

KITTI pose files hold camera-0 poses: the height is along the first camera's y axis (down). That
axis leans about a degree from the vertical, which moves a height by 2 cm across a 1 m radius.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from selfvoxelo.errors import SelfVoxeLOError
from selfvoxelo.geometry.pose_files import read_kitti_poses


def revisit_height_gaps(poses: np.ndarray, radius: float, min_gap: int) -> np.ndarray:
    """|height difference|, m, of every pair of frames at least `min_gap` apart whose positions lie
    within `radius` of each other across the ground (camera x and z)."""
    position = poses[:, :3, 3]
    pairs = np.array(sorted(cKDTree(position[:, [0, 2]]).query_pairs(radius)), dtype=np.int64).reshape(-1, 2)
    pairs = pairs[np.abs(pairs[:, 1] - pairs[:, 0]) >= min_gap]
    return np.abs(position[pairs[:, 1], 1] - position[pairs[:, 0], 1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("poses", type=Path, nargs="+", help="KITTI poses files (camera-0 frame)")
    parser.add_argument("--radius", type=float, default=1.0, help="m across the ground that count as one spot")
    parser.add_argument("--min-gap", type=int, default=300, help="frames between two passes (300: 30 s at 10 Hz)")
    args = parser.parse_args()
    try:
        trajectories = [(path, read_kitti_poses(path)) for path in args.poses]
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    print("| poses | frames | revisit pairs | median height gap m | 90th percentile m | max m |")
    print("|---|---|---|---|---|---|")
    for path, poses in trajectories:
        gaps = revisit_height_gaps(poses, args.radius, args.min_gap)
        if len(gaps) == 0:
            print(f"| {path.name} | {len(poses)} | 0 | - | - | - |")
            continue
        median, p90, top = np.median(gaps), np.percentile(gaps, 90), gaps.max()
        print(f"| {path.name} | {len(poses)} | {len(gaps)} | {median:.2f} | {p90:.2f} | {top:.2f} |")


if __name__ == "__main__":
    main()
