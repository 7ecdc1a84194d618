"""Measure a checkpoint's own yaw on its training sequences, as the end of training does, and write
it into the checkpoint (`model.own_yaw_bias_deg`, taken off its motion at inference): for
checkpoints trained before training measured it, to measure it on other data, or after
`set_inference.py --refine-passes N --own-yaw-deg 0` (it is measured through the checkpoint's
passes). Reads no ground truth. `--pairs 0` writes 0 (no correction). `--plane-y M` mirrors
about the plane y = M m instead of y = 0 (at half a cell, every stride-2 sub-grid of the net maps
onto itself); with `--print-only` the checkpoint is left as it is.

    PYTHONPATH=src python scripts/measure_own_yaw.py CHECKPOINT --data ROOT --sequences 00 01 02 [--pairs 120]
        [--plane-y M] [--print-only]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.model.checkpoint import load_model, set_inference  # noqa: E402
from selfvoxelo.model.network import read_plainly  # noqa: E402
from selfvoxelo.training.own_bias import own_yaw_deg  # noqa: E402
from selfvoxelo.training.pairs import SweepPairs, open_training_sequences  # noqa: E402

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--sequences", nargs="+", required=True)
    parser.add_argument("--pairs", type=int, default=120)
    parser.add_argument("--plane-y", type=float, default=0.0, help="mirror about y = this (m)")
    parser.add_argument("--print-only", action="store_true", help="measure, and leave the checkpoint as it is")
    args = parser.parse_args()
    torch.set_num_threads(2)
    try:
        own, error = 0.0, 0.0
        if args.pairs:
            pairs = SweepPairs(open_training_sequences(args.data, args.sequences))
            own, error = own_yaw_deg(
                read_plainly(load_model(args.checkpoint).eval()), pairs, args.pairs, progress=True, plane_y=args.plane_y
            )
        if not args.print_only:
            set_inference(args.checkpoint, own_yaw_bias_deg=round(own, 5))
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    written = "measured" if args.print_only else "model.own_yaw_bias_deg ="
    print(f"{args.checkpoint}: {written} {own:+.5f} (+-{error:.5f}) deg a frame")
