"""Do a sweep's lasers start off the sensor's axis? Each laser's elevation against 1 / range.

A laser that leaves the head `h` metres above the axis (along the normal of its beam in the
vertical plane) writes a point at range r from the origin with elevation theta + asin(h / r):
near points look higher. The probe splits a KITTI-layout sweep into its lasers where the azimuth
wraps (the `.bin` files hold them laser by laser), fits theta and h by least squares on 1 / r,
and prints both with the spread of the elevations before and after the fit. It then fits each
block of 32 lasers' offsets as a line over the laser index, the model the simulator uses
(`simulation/sensor.py`).

    python research/laser_offsets.py --data ROOT --sequence 07 [--frames 0 1 2 3 4] [--every 4]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import SelfVoxeLOError

BLOCK = 32  # lasers in each of the HDL-64E's two blocks


def lasers(points: np.ndarray) -> list[np.ndarray]:
    """Indices of each laser's points: a new laser starts where the azimuth wraps back."""
    azimuth = np.degrees(np.arctan2(points[:, 1], points[:, 0])) % 360
    return np.split(np.arange(len(points)), np.flatnonzero(np.diff(azimuth) < -90) + 1)


def fit_laser(points: np.ndarray) -> tuple[float, float, float, float]:
    """theta (deg), h (m), and the median absolute deviation (deg) of the elevations before and
    after removing asin(h / r)."""
    r = np.linalg.norm(points[:, :3], axis=1)
    elevation = np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1]))
    design = np.column_stack([np.ones(len(r)), 1.0 / r])
    (theta, h), *_ = np.linalg.lstsq(design, elevation, rcond=None)
    residual = elevation - theta - np.arcsin(np.clip(h / r, -1, 1))
    before = np.median(np.abs(elevation - np.median(elevation)))
    after = np.median(np.abs(residual - np.median(residual)))
    return float(np.degrees(theta)), float(h), float(np.degrees(before)), float(np.degrees(after))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True)
    parser.add_argument("--sequence", required=True)
    parser.add_argument("--frames", type=int, nargs="+", default=[0])
    parser.add_argument("--every", type=int, default=4, help="print every Nth laser")
    args = parser.parse_args()
    try:
        seq = open_dataset(args.data, args.sequence)
        sweeps = [seq[i] for i in args.frames]
    except (SelfVoxeLOError, IndexError) as error:
        sys.exit(f"error: {error}")
    fits = []  # [frames, lasers, 4]
    for points in sweeps:
        split = lasers(points)
        if len(split) != 2 * BLOCK:
            sys.exit(f"error: {args.data} {args.sequence}: {len(split)} lasers found where the azimuth wraps, not 64")
        fits.append([fit_laser(points[i]) for i in split])
    table = np.median(np.asarray(fits), axis=0)  # each laser's median over the frames
    print(f"{'laser':>5} {'theta deg':>10} {'h m':>7} {'spread deg':>11} {'after fit':>10}")
    for k in range(0, len(table), args.every):
        theta, h, before, after = table[k]
        print(f"{k:>5} {theta:>10.3f} {h:>7.3f} {before:>11.3f} {after:>10.4f}")
    for block, name in ((0, "upper"), (1, "lower")):
        rows = table[block * BLOCK : (block + 1) * BLOCK]
        slope, first = np.polyfit(np.arange(BLOCK), rows[:, 1], 1)
        worst = np.max(np.abs(first + slope * np.arange(BLOCK) - rows[:, 1]))
        print(
            f"{name} block: h from {first:.3f} m (top laser) to {first + slope * (BLOCK - 1):.3f} m, "
            f"a line within {worst * 1e3:.1f} mm; spread {np.median(rows[:, 2]):.3f} -> {np.median(rows[:, 3]):.4f} deg"
        )


if __name__ == "__main__":
    main()
