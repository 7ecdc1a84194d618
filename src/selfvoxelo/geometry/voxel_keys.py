"""One int64 key per voxel of a grid, for sorting, uniqueness and lookup with NumPy alone."""

from __future__ import annotations

import numpy as np

_OFFSET = 1 << 20  # voxel indices in [-2^20, 2^20) on each axis: 1000 km at 1 m voxels


def pack_cells(cells: np.ndarray) -> np.ndarray:
    """Integer voxel indices [..., 3] as one int64 key each (21 bits an axis)."""
    shifted = np.asarray(cells, dtype=np.int64) + _OFFSET
    return (shifted[..., 0] << 42) | (shifted[..., 1] << 21) | shifted[..., 2]


def voxel_cells(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """The integer index [N, 3] of the voxel each point falls in."""
    return np.floor(np.asarray(xyz) / voxel_m).astype(np.int64)


def voxel_keys(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """The key of the voxel each point [N, 3] falls in."""
    return pack_cells(voxel_cells(xyz, voxel_m))
