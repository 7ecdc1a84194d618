"""The Velodyne HDL-64E as KITTI recorded it: its lasers' nominal elevations and vertical offsets,
and the laser a point came from when the file does not say.

Each laser leaves the head `LASER_OFFSETS_M` above the sensor's axis, along the normal of its beam
in the vertical plane. A point it reads at range r from the origin then shows an elevation of
theta + asin(h / r): a laser's points do not lie on one cone, and near points sit higher, by more
than the lasers' spacing within a few metres.
"""

from __future__ import annotations

import numpy as np

# Nominal elevations (deg), top to bottom: 32 lasers from +2.0 to -8.33 and 32 from -8.83 to -24.8
# (Velodyne's data sheet).
UPPER_BLOCK_DEG = np.linspace(2.0, -8.33, 32)
LOWER_BLOCK_DEG = np.linspace(-8.83, -24.8, 32)
ELEVATIONS_DEG = np.concatenate([UPPER_BLOCK_DEG, LOWER_BLOCK_DEG])
# Where each laser starts above the axis, metres: a line over each block's 32 lasers, fitted to
# real KITTI 07 by `research/laser_offsets.py` (docs/simulator.md). An HDL-64E's calibration file
# holds such an offset per laser (`vert_offset_correction`); its horizontal offset of a few cm is
# not modelled.
LASER_OFFSETS_M = np.concatenate([np.linspace(0.209, 0.196, 32), np.linspace(0.125, 0.106, 32)])

_CHUNK = 1 << 15  # points a chunk: the [chunk, 64] table stays small


def lasers_by_elevation(xyz: np.ndarray) -> np.ndarray:
    """Laser (0 = top) of each [N, >=3] point: the one whose beam, leaving its offset above the
    axis, passes nearest in elevation at the point's range."""
    xyz = np.asarray(xyz[:, :3], dtype=np.float64)
    horizontal = np.hypot(xyz[:, 0], xyz[:, 1])
    elevation = np.arctan2(xyz[:, 2], horizontal)
    distance = np.maximum(np.hypot(horizontal, xyz[:, 2]), LASER_OFFSETS_M.max())
    theta = np.radians(ELEVATIONS_DEG)
    laser = np.empty(len(xyz), dtype=np.int64)
    for start in range(0, len(xyz), _CHUNK):
        part = slice(start, start + _CHUNK)
        expected = theta + np.arcsin(LASER_OFFSETS_M / distance[part, None])  # [chunk, 64]
        laser[part] = np.argmin(np.abs(elevation[part, None] - expected), axis=1)
    return laser
