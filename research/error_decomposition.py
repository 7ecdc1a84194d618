"""Which part of an estimated trajectory costs its KITTI error: the yaw, the rest of the rotation, or
the translation?

Each per-frame motion of the estimate is rebuilt with one part taken from the ground truth, and the
rebuilt trajectory is scored again: with the true rotation (only the translations left wrong), the
true yaw (pitch, roll and translation left), the true translation (rotation left), and the true step
lengths (the estimate's step directions kept: what a scale error costs). It also prints the
estimate's yaw against the truth (least-squares slope and offset, deg a frame) and its path length
over the true one. Scored in the LiDAR frame (the benchmark scores in the camera frame; the figures
differ in the second decimal). A diagnosis, not a method: it reads the ground truth.

    python research/error_decomposition.py --data ROOT --sequence 03 --estimate RUN/03.txt
    python research/error_decomposition.py --ground-truth ../shared/data/kitti_poses/00.txt \
        --estimate ../shared/data/reference_results/IMLS/00.txt --frames 681

`--ground-truth` reads the truth from a KITTI poses file instead of a dataset (no sweeps needed;
both files are turned from KITTI's camera axes to the LiDAR's, without the small calibration
rotation). `--frames N` scores the first N frames only.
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
from selfvoxelo.geometry.frames import camera_to_lidar
from selfvoxelo.geometry.pose_files import read_kitti_poses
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


# camera 0 -> LiDAR axes on KITTI's car: x forward is the camera's z, y left its -x, z up its -y
NOMINAL_LIDAR_TO_CAMERA = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0, 0, 0, 1]])


def with_step_lengths(estimate: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The estimate's motions with their translations scaled to `lengths`, directions kept."""
    out = estimate.copy()
    own = np.linalg.norm(estimate[:, :3, 3], axis=1)
    out[:, :3, 3] *= (lengths / np.maximum(own, 1e-9))[:, None]
    return out


def read_trajectories(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    """(truth, estimate) as LiDAR-frame poses, cut to `--frames`."""
    if args.ground_truth is not None:
        truth = camera_to_lidar(read_kitti_poses(args.ground_truth), NOMINAL_LIDAR_TO_CAMERA)
        estimate = camera_to_lidar(read_kitti_poses(args.estimate), NOMINAL_LIDAR_TO_CAMERA)
    else:
        if args.data is None:
            raise SelfVoxeLOError("give --data (a dataset root) or --ground-truth (a KITTI poses file)")
        sequence = open_dataset(args.data, args.sequence)
        if sequence.poses is None:
            raise SelfVoxeLOError(f"{args.data}: sequence {args.sequence} has no ground truth")
        truth, estimate = sequence.poses, sequence.read_estimate(args.estimate)
    if args.frames is None and len(estimate) != len(truth):
        raise SelfVoxeLOError(f"{args.estimate}: {len(estimate)} poses for {len(truth)} in the truth")
    n = len(truth) if args.frames is None else args.frames
    if not 2 <= n <= min(len(truth), len(estimate)):
        raise SelfVoxeLOError(f"--frames {n}: the trajectories have {len(truth)} and {len(estimate)} poses")
    return truth[:n], estimate[:n]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="dataset root with the sequence's ground truth")
    parser.add_argument("--sequence", default="03")
    parser.add_argument("--ground-truth", type=Path, help="KITTI poses file of the truth, instead of --data")
    parser.add_argument("--estimate", type=Path, required=True, help="KITTI poses file (camera-0 frame)")
    parser.add_argument("--frames", type=int, help="score the first N frames only")
    args = parser.parse_args()
    try:
        truth, estimate = (frame_motions(poses) for poses in read_trajectories(args))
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
        ("true step lengths", with_step_lengths(estimate, np.linalg.norm(truth[:, :3, 3], axis=1))),
    ]:
        scores = kitti_scores(truth, motions)
        print(f"| {name} | {scores['t_rel']:.2f} | {scores['r_rel']:.2f} |")


if __name__ == "__main__":
    main()
