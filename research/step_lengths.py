"""Does a trajectory read the car's speed? Its step lengths against the true ones, block by block.

Reads a trajectory that `odometry` or `benchmark` wrote (NN.txt) and the sequence's ground truth,
and prints, for each block of frames, the mean true step length and the mean of the step read
minus the true one, in metres. A method that keeps the last motion where the map says nothing
shows a growing shortfall as the car speeds up. Reads the ground truth: a diagnosis, never
training.

    python research/step_lengths.py --data ROOT --sequence 05 --estimate RUN/05/05.txt [--block 30]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import SelfVoxeLOError
from selfvoxelo.geometry import relative_poses, translation_norm


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True)
    parser.add_argument("--sequence", required=True)
    parser.add_argument("--estimate", required=True, help="a trajectory in KITTI format, one pose a sweep")
    parser.add_argument("--block", type=int, default=30, help="frames a row")
    args = parser.parse_args()
    try:
        seq = open_dataset(args.data, args.sequence)
        if seq.poses is None:
            raise SelfVoxeLOError(f"{args.data}: sequence {args.sequence} has no ground truth to score against")
        estimate = seq.read_estimate(args.estimate)
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    true, read = (translation_norm(relative_poses(poses)) for poses in (seq.poses, estimate))
    print(f"{'frames':>10} {'true step m':>12} {'read - true m':>14}")
    for start in range(0, len(true), args.block):
        end = min(start + args.block, len(true))
        shortfall = np.mean(read[start:end] - true[start:end])
        print(f"{f'{start}-{end - 1}':>10} {np.mean(true[start:end]):>12.2f} {shortfall:>+14.2f}")


if __name__ == "__main__":
    main()
