"""Which part of an estimated trajectory costs its KITTI error: the yaw, the rest of the rotation,
or the translation?

Each per-frame motion of the estimate is rebuilt with one part taken from the ground truth, and
the rebuilt trajectory is scored again: with the true rotation (only the translations left wrong),
the true yaw (pitch, roll and translation left), the true translation (rotation left). It also
prints the estimate's yaw against the truth (least-squares slope and offset, deg a frame) and its
path length over the true one. Scored in the LiDAR frame (the benchmark scores in the camera
frame; the figures differ in the second decimal). A diagnosis, not a method: it reads the ground truth.

    python research/error_decomposition.py --data ROOT --sequence 03 --estimate RUN/03.txt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import SelfVoxeLOError
from selfvoxelo.evaluation.kitti_metric import segment_errors
from selfvoxelo.geometry import accumulate
from selfvoxelo.simulation.trajectory import rotation_zyx


def frame_motions(poses: np.ndarray) -> np.ndarray:
    """[N - 1, 4, 4] motions T_{i-1}^-1 T_i with a general inverse, as the devkit (kitti_metric.py):
    pose files hold 6-7 digits, and geometry.relative_poses' transpose inverse moved a net's t_rel on
    town 03 from 18.80 to 18.51 %, away from the benchmark's 18.82."""
    return np.linalg.inv(poses[:-1]) @ poses[1:]


def yaw_of(motions: np.ndarray) -> np.ndarray:
    return np.arctan2(motions[:, 1, 0], motions[:, 0, 0])


def with_yaw(estimate: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """The estimate's motions with their yaw replaced by `yaw` (radians; R = Rz(yaw) Rz(-est) R)."""
    out = estimate.copy()
    change = yaw - yaw_of(estimate)
    correction = rotation_zyx(change, np.zeros_like(change), np.zeros_like(change))
    out[:, :3, :3] = correction @ estimate[:, :3, :3]
    return out


def yaw_fit(truth: np.ndarray, motions: np.ndarray) -> tuple[float, float]:
    """(slope, offset in deg a frame) of least squares of the motions' yaw against the truth's."""
    slope, offset = np.polyfit(np.degrees(yaw_of(truth)), np.degrees(yaw_of(motions)), 1)
    return float(slope), float(offset)


def path_ratio(truth: np.ndarray, motions: np.ndarray) -> float:
    return float(np.linalg.norm(motions[:, :3, 3], axis=1).sum() / np.linalg.norm(truth[:, :3, 3], axis=1).sum())


def kitti_scores(truth: np.ndarray, motions: np.ndarray) -> dict:
    """The KITTI metric's summary (t_rel, r_rel) of the trajectory the motions chain into."""
    return segment_errors(accumulate(truth), accumulate(motions)).summary()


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
        estimate = frame_motions(sequence.read_estimate(args.estimate))
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")

    slope, offset = yaw_fit(truth, estimate)
    print(
        f"{args.estimate}: yaw = {slope:.2f} x true {offset:+.3f} deg a frame; "
        f"path {path_ratio(truth, estimate):.3f} x the true one"
    )
    true_rotation, true_translation = estimate.copy(), estimate.copy()
    true_rotation[:, :3, :3] = truth[:, :3, :3]
    true_translation[:, :3, 3] = truth[:, :3, 3]
    print("| motions | t_rel % | r_rel deg/100 m |\n|---|---|---|")
    for name, motions in [
        ("as estimated", estimate),
        ("true rotation", true_rotation),
        ("true yaw", with_yaw(estimate, yaw_of(truth))),
        ("true translation", true_translation),
    ]:
        scores = kitti_scores(truth, motions)
        print(f"| {name} | {scores['t_rel']:.2f} | {scores['r_rel']:.2f} |")


if __name__ == "__main__":
    main()
