"""How far off is a net's reading of one step, and of a step several sweeps long?

Pairs sweeps `gap` apart at the given frames, deskews each sweep with its true motion (so only the
reading is scored), reads each pair once (one pass, not mirrored nor backwards) and prints, per
checkpoint and gap, the median error of the translation read, in metres, with the first few
read and true step lengths. Reads the ground truth: a diagnosis, never training.

    python research/step_error.py --data ROOT --sequence 00 --gaps 1 10 --frames 100 130 160 [C.pt ...]

Without a checkpoint it reads the shipped model.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import SelfVoxeLOError
from selfvoxelo.geometry import inverse_pose
from selfvoxelo.inference import MotionPredictor
from selfvoxelo.model.checkpoint import load_model
from selfvoxelo.training.teacher import deskewed_by
from selfvoxelo.zoo import shipped_model

PLAIN = {"refine_passes": 1, "mirror_average": False, "reverse_average": False}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="*", help="checkpoints to read (default: the shipped model)")
    parser.add_argument("--data", required=True)
    parser.add_argument("--sequence", required=True)
    parser.add_argument("--gaps", type=int, nargs="+", default=[1, 10])
    parser.add_argument("--frames", type=int, nargs="+", default=list(range(100, 400, 30)))
    args = parser.parse_args()
    try:
        seq = open_dataset(args.data, args.sequence)
        if seq.poses is None:
            raise SelfVoxeLOError(f"{args.data}: sequence {args.sequence} has no ground truth to score against")
        poses = seq.poses
        last = max(args.frames) + max(args.gaps)
        if min(args.frames) < 1 or last >= len(seq):
            raise SelfVoxeLOError(f"frames and gaps reach sweep {last}; the sequence has {len(seq)} (from 1)")

        def deskewed(k: int) -> np.ndarray:
            return deskewed_by(seq, poses, k, seq[k])

        print("| checkpoint | gap | median error m | read m (first 4) | true m (first 4) |")
        print("|---|---|---|---|---|")
        for path in args.checkpoints or [shipped_model()]:
            predictor = MotionPredictor(load_model(path).eval()).with_settings(**PLAIN)
            for gap in args.gaps:
                errors, read, true = [], [], []
                for a in args.frames:
                    b = a + gap
                    motion = inverse_pose(poses[b]) @ poses[a]  # x_b = M x_a, as the net reads it
                    _, t = predictor.predict(deskewed(a), deskewed(b))
                    errors.append(np.linalg.norm(t - motion[:3, 3]))
                    read.append(np.linalg.norm(t))
                    true.append(np.linalg.norm(motion[:3, 3]))
                first = lambda v: " ".join(f"{x:.2f}" for x in v[:4])  # noqa: E731
                print(f"| {path} | {gap} | {np.median(errors):.3f} | {first(read)} | {first(true)} |")
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    main()
