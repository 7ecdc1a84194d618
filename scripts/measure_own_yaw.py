"""Measure a checkpoint's own yaw on its training sequences, as the end of training does, and write
it into the checkpoint (`model.own_yaw_bias_deg`, taken off every reading at inference): for
checkpoints trained before training measured it, or to measure it on other data. Reads no ground
truth. `--pairs 0` writes 0 (no correction).

    PYTHONPATH=src python scripts/measure_own_yaw.py CHECKPOINT --data ROOT --sequences 00 01 02 [--pairs 120]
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
from selfvoxelo.training.own_bias import own_yaw_deg  # noqa: E402
from selfvoxelo.training.pairs import SweepPairs, open_training_sequences  # noqa: E402

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--sequences", nargs="+", required=True)
    parser.add_argument("--pairs", type=int, default=120)
    args = parser.parse_args()
    torch.set_num_threads(2)
    try:
        own, error = 0.0, 0.0
        if args.pairs:
            pairs = SweepPairs(open_training_sequences(args.data, args.sequences))
            own, error = own_yaw_deg(load_model(args.checkpoint).eval(), pairs, args.pairs, progress=True)
        set_inference(args.checkpoint, own_yaw_bias_deg=round(own, 5))
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")
    print(f"{args.checkpoint}: model.own_yaw_bias_deg = {own:+.5f} (+-{error:.5f}) deg a frame")
