"""Which scan-to-map fits leave a direction of translation weak, and how far off they are along it?

Runs `cv+mapping` over a sequence and, for each frame, takes its fit's weakest direction of
translation (the smallest eigenvector of small_gicp's Gauss-Newton Hessian, rotation marginalised
out) and its share of the strongest direction's information. Prints, by bands of that share,
how many frames fall in each and the median error of the fit's step along the weak direction, in
metres (from the ground truth). Reads the ground truth: a diagnosis, never training.

    python research/weak_directions.py --data ROOT --sequence 05 [--frames 0:500]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import SelfVoxeLOError
from selfvoxelo.geometry import inverse_pose, relative_poses
from selfvoxelo.odometry.mapping import ConstantVelocityWithMapping
from selfvoxelo.odometry.method import Runtime
from selfvoxelo.odometry.pipeline import OdometryPipeline, parse_frames

BANDS = (0.0, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0)


def weakest_translation(hessian: np.ndarray) -> tuple[float, np.ndarray]:
    """(share of the strongest direction's information, unit direction in the sweep's frame) of the
    weakest direction of translation of a fit whose Hessian is small_gicp's (rotation, then
    translation, of a step on the right); the rotation is left free to follow (Schur complement)."""
    rotation, cross, translation = hessian[:3, :3], hessian[:3, 3:], hessian[3:, 3:]
    values, vectors = np.linalg.eigh(translation - cross.T @ np.linalg.solve(rotation, cross))
    return float(values[0] / values[-1]), vectors[:, 0]


class RecordingMapping(ConstantVelocityWithMapping):
    """cv+mapping that records each frame's fit (`_align` runs once a frame here)."""

    def reset(self) -> None:
        super().reset()
        self.records = []  # weakest_translation of each registered frame's fit

    def _align(self, cloud, starts, interval_s):
        fit = super()._align(cloud, starts, interval_s)
        self.records.append(weakest_translation(np.asarray(fit.H)))
        return fit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True)
    parser.add_argument("--sequence", required=True)
    parser.add_argument("--frames", default=None, help="A:B of the sequence (default: all)")
    args = parser.parse_args()
    try:
        seq = open_dataset(args.data, args.sequence)
        if seq.poses is None:
            raise SelfVoxeLOError(f"{args.data}: sequence {args.sequence} has no ground truth to score against")
        frames = parse_frames(args.frames, len(seq))
        method = RecordingMapping(runtime=Runtime())
        result = OdometryPipeline(seq, method, frames, progress=False).run()
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    truth = result.ground_truth
    if len(method.records) != len(frames) - 1:
        sys.exit("error: some frames fell back before their fit; the records do not line up with the frames")
    shares, errors = [], []
    for (share, direction), estimated, true in zip(method.records, relative_poses(result.poses), relative_poses(truth)):
        off = (inverse_pose(true) @ estimated)[:3, 3]  # in the sweep's frame, as the direction
        shares.append(share)
        errors.append(abs(float(off @ direction)))
    shares, errors = np.asarray(shares), np.asarray(errors)
    typical = np.median(shares)
    print(f"{seq.name}: {len(shares)} fits; share of the weakest direction's information, median {typical:.4f}")
    print(f"{'share band':>16} {'frames':>7} {'median m off along it':>22}")
    for low, high in zip(BANDS[:-1], BANDS[1:]):
        inside = (shares >= low) & (shares < high)
        median = f"{np.median(errors[inside]):.3f}" if inside.any() else "-"
        print(f"{f'{low:g}-{high:g}':>16} {int(inside.sum()):>7} {median:>22}")


if __name__ == "__main__":
    main()
