"""What motion does a trained net see when a sweep is paired with itself moved by a known amount?

Each probe moves a copy of the sweep by a shift along x or y or a yaw about the sensor's z axis
and prints the motion the net reads (as its `inference.motion_readout` says). A net that sees
sideways motion finds the y shifts as well as the x shifts; one trained on forward drives alone
does not (docs/lab/training_experiments.md). With `--x-shifts`, it prints instead the mean t_x found
over the frames for each forward shift: how far a net reads a motion where a sequence's scenery
shows it (a highway's guard rails and open verges show a forward motion poorly); `--one-pass`
reads each pair once (one pass, not mirrored nor backwards), whatever the checkpoint's reading.

    python research/displacement_probe.py CHECKPOINT --data ROOT --sequence 03 --frames 100 400 700
    python research/displacement_probe.py CHECKPOINT --data ROOT --sequence 01 --x-shifts -2 -1 0 1 2
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import SelfVoxeLOError
from selfvoxelo.geometry import yaw_deg
from selfvoxelo.inference import MotionPredictor
from selfvoxelo.model.checkpoint import load_model
from selfvoxelo.training.augment import rotate_about_z

PROBES = [
    ("x +0.5 m", (0.5, 0.0), 0.0),
    ("x -0.5 m", (-0.5, 0.0), 0.0),
    ("y +0.5 m", (0.0, 0.5), 0.0),
    ("y -0.5 m", (0.0, -0.5), 0.0),
    ("yaw +2 deg", (0.0, 0.0), 2.0),
    ("yaw -2 deg", (0.0, 0.0), -2.0),
]


def moved(points: np.ndarray, shift: tuple[float, float], yaw: float) -> np.ndarray:
    """The sweep as seen after the world moved by the yaw (degrees), then the shift (x_t = R x + t)."""
    out = rotate_about_z(points, np.radians(yaw)) if yaw else points.copy()
    out[:, :2] += np.asarray(shift, dtype=out.dtype)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path, nargs="?", help="default: the shipped model")
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--sequence", default="03")
    parser.add_argument("--frames", type=int, nargs="+", default=[100, 400, 700])
    parser.add_argument(
        "--x-shifts", type=float, nargs="+", help="forward shifts (m) to read, averaged over the frames"
    )
    parser.add_argument("--one-pass", action="store_true", help="one pass, not mirrored nor backwards")
    args = parser.parse_args()
    try:
        from selfvoxelo.zoo import shipped_model

        checkpoint = args.checkpoint or shipped_model()
        net = MotionPredictor(load_model(checkpoint).eval())
        if args.one_pass:
            net = net.with_settings(refine_passes=1, mirror_average=False, reverse_average=False)
        sequence = open_dataset(args.data, args.sequence)
        print(f"{checkpoint.name} ({net.settings.motion_readout} readout), sequence {args.sequence}")
        if args.x_shifts:
            print(f"frames {' '.join(map(str, args.frames))}\n| moved by x m | found t_x m (mean) |\n|---|---|")
            for shift in args.x_shifts:
                found = [
                    net.predict(sweep, moved(sweep, (shift, 0.0), 0.0))[1][0]
                    for sweep in (sequence[frame] for frame in args.frames)
                ]
                print(f"| {shift:+.2f} | {np.mean(found):+.3f} |")
            return
        print("| frame | moved by | found t_x m | t_y m | yaw deg |\n|---|---|---|---|---|")
        for frame in args.frames:
            sweep = sequence[frame]
            for name, shift, yaw in PROBES:
                R, t = net.predict(sweep, moved(sweep, shift, yaw))
                print(f"| {frame} | {name} | {t[0]:.3f} | {t[1]:.3f} | {yaw_deg(R):.3f} |")
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    main()
