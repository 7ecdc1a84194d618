"""Which part of an estimated trajectory costs its KITTI error: the yaw, the rest of the rotation,
or the translation?

Each per-frame motion of the estimate is rebuilt with one part taken from the ground truth, and
the rebuilt trajectory is scored again: with the true rotation (only the translations left wrong),
the true yaw (pitch, roll and translation left), the true translation (rotation left). It also
prints the estimate's yaw against the truth (least-squares slope and offset, deg a frame) and its
path length over the true one. Scored in the LiDAR frame (the benchmark scores in the camera
frame; the figures differ in the second decimal). A diagnosis, not a method: it reads the ground truth.

    PYTHONPATH=src python scripts/error_decomposition.py --data ROOT --sequence 03 --estimate RUN/03.txt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from selfvoxelo.datasets import open_dataset  # noqa: E402
from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.evaluation.kitti_metric import segment_errors  # noqa: E402
from selfvoxelo.geometry.frames import camera_to_lidar  # noqa: E402
from selfvoxelo.geometry.pose_files import read_kitti_poses  # noqa: E402


def frame_motions(poses: np.ndarray) -> np.ndarray:
    """[N - 1, 4, 4] motions T_{i-1}^-1 T_i."""
    return np.linalg.inv(poses[:-1]) @ poses[1:]


def chained(motions: np.ndarray) -> np.ndarray:
    poses = np.empty((len(motions) + 1, 4, 4))
    poses[0] = np.eye(4)
    for i, motion in enumerate(motions):
        poses[i + 1] = poses[i] @ motion
    return poses


def yaw_of(motions: np.ndarray) -> np.ndarray:
    return np.arctan2(motions[:, 1, 0], motions[:, 0, 0])


def rotation_z(angles: np.ndarray) -> np.ndarray:
    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros((len(angles), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


def with_true_yaw(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """The estimate's motions with their yaw replaced by the truth's (R = Rz(true) Rz(-est) R)."""
    out = estimate.copy()
    correction = rotation_z(yaw_of(truth) - yaw_of(estimate))
    out[:, :3, :3] = correction @ estimate[:, :3, :3]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset root with the sequence's ground truth")
    parser.add_argument("--sequence", default="03")
    parser.add_argument("--estimate", type=Path, required=True, help="KITTI poses file (camera-0 frame)")
    args = parser.parse_args()
    try:
        sequence = open_dataset(args.data, args.sequence)
        if sequence.poses is None:
            raise SelfVoxeLOError(f"{args.data}: sequence {args.sequence} has no ground truth")
        truth = frame_motions(sequence.poses)
        estimate = frame_motions(camera_to_lidar(read_kitti_poses(args.estimate), sequence.lidar_to_camera))
        if len(estimate) != len(truth):
            raise SelfVoxeLOError(f"{args.estimate}: {len(estimate) + 1} poses, the sequence has {len(truth) + 1}")
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")

    slope, offset = np.polyfit(np.degrees(yaw_of(truth)), np.degrees(yaw_of(estimate)), 1)
    path = np.linalg.norm(estimate[:, :3, 3], axis=1).sum() / np.linalg.norm(truth[:, :3, 3], axis=1).sum()
    print(f"{args.estimate}: yaw = {slope:.2f} x true {offset:+.3f} deg a frame; path {path:.3f} x the true one")
    true_rotation, true_translation = estimate.copy(), estimate.copy()
    true_rotation[:, :3, :3] = truth[:, :3, :3]
    true_translation[:, :3, 3] = truth[:, :3, 3]
    print("| motions | t_rel % | r_rel deg/100 m |\n|---|---|---|")
    for name, motions in [("as estimated", estimate), ("true rotation", true_rotation),
                          ("true yaw", with_true_yaw(estimate, truth)), ("true translation", true_translation)]:
        scores = segment_errors(chained(truth), chained(motions)).summary()
        print(f"| {name} | {scores['t_rel']:.2f} | {scores['r_rel']:.2f} |")


if __name__ == "__main__":
    main()
