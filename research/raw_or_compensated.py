"""Were a sequence's sweeps compensated for the car's motion, or are they raw?

In a raw sweep every point lies where its laser saw it, in the sensor frame of its own firing
time, so each laser's elevations follow theta + asin(h / r) from the origin to a thousandth of a
degree (`laser_offsets.py`). Compensation moves each point by the motion between its firing time
and the reference time, which shifts near points' elevations: at 9 m/s a laser's elevations
spread by about 0.08 deg (real KITTI 00). The probe fits that model to each sweep three ways:
as it is, with a compensation by the ground-truth motion undone, and with one applied. The way
with the smallest spread says what the sweep is. It needs the sequence's poses and a car that
moves (at standstill all three agree).

    python research/raw_or_compensated.py --data ROOT --sequence 00 [--frames 1 5]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from laser_offsets import BLOCK, fit_laser, lasers

from selfvoxelo import geometry as g
from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import SelfVoxeLOError
from selfvoxelo.odometry.deskew import deskew

WAYS = ("as it is", "compensation undone", "compensated")


def spread_deg(points: np.ndarray) -> float:
    """Median over the lasers of each one's elevation spread after the fit, degrees."""
    split = lasers(points)
    if len(split) != 2 * BLOCK:
        raise SelfVoxeLOError(f"{len(split)} lasers found where the azimuth wraps, not 64")
    return float(np.median([fit_laser(points[i])[3] for i in split]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True)
    parser.add_argument("--sequence", required=True)
    parser.add_argument("--frames", type=int, nargs="+", default=[1])
    args = parser.parse_args()
    try:
        seq = open_dataset(args.data, args.sequence)
        if seq.poses is None:
            raise SelfVoxeLOError(f"{args.data} {args.sequence}: no ground-truth poses")
        steps = g.relative_poses(seq.poses)  # steps[i]: sweep i -> sweep i + 1
        print(f"{'frame':>5} {'step m':>7} " + " ".join(f"{way:>20}" for way in WAYS) + "  verdict")
        for frame in args.frames:
            if not 1 <= frame < len(seq) - 1:
                raise SelfVoxeLOError(f"frame {frame}: the probe needs frames 1-{len(seq) - 2} (a sweep on each side)")
            # the motion over the sweep's own revolution: from the sweep before it to the one after
            points, motion = seq[frame], steps[frame - 1] @ steps[frame]
            interval = float(seq.timestamps[frame + 1] - seq.timestamps[frame - 1])
            spreads = [
                spread_deg(points),
                spread_deg(deskew(points, g.inverse_pose(motion), interval)),
                spread_deg(deskew(points, motion, interval)),
            ]
            verdict = ("raw", "compensated", "skewed the other way")[int(np.argmin(spreads))]
            step = np.linalg.norm(motion[:3, 3]) / 2
            print(f"{frame:>5} {step:>7.3f} " + " ".join(f"{s:>16.4f} deg" for s in spreads) + f"  {verdict}")
    except (SelfVoxeLOError, IndexError) as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    main()
