"""Voxel averaging: each occupied cell of a regular grid becomes the mean of its points' features.

The feature of a point is [x, y, z, nx, ny, nz, r]; a voxel's is the arithmetic mean over its
points (paper Sec. 3.1), with the mean normal renormalised (a zero mean normal stays zero). Voxels
come out sorted by cell (z, y, x), so the result does not depend on the order of the points.

When a sweep occupies more cells than `max_voxels`, the voxels **nearest to the sensor** (by the
range of their mean point; ties broken by cell) are kept: far voxels hold the fewest points and the
least reliable geometry (the paper's argument for the spherical loss), and the rule is
deterministic and independent of point order.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class VoxelGrid:
    """A regular grid: `voxel_size` and `extent_min` in metres (x, y, z); `shape` in cells (z, y, x)."""

    voxel_size: tuple[float, float, float]
    extent_min: tuple[float, float, float]
    shape: tuple[int, int, int]


@dataclass(frozen=True)
class Voxels:
    features: torch.Tensor  # [V, 7] float32 mean [x, y, z, nx, ny, nz, r]
    coords: torch.Tensor  # [V, 3] int32 cell (z, y, x), sorted
    counts: torch.Tensor  # [V] int32 points per voxel
    point_voxel: torch.Tensor  # [N] int64 voxel of each input point, -1 outside the grid or dropped


def _nearest(range2: torch.Tensor, count: int) -> torch.Tensor:
    """Mask of the `count` smallest values, ties at the threshold taken in order (here: by cell);
    a selection, not a sort, so it costs one pass over the voxels."""
    threshold = torch.kthvalue(range2, count).values
    below = range2 < threshold
    tie = range2 == threshold
    return below | (tie & (tie.cumsum(0) <= count - below.sum()))


def voxelize(points: torch.Tensor, normals: torch.Tensor, grid: VoxelGrid, max_voxels: int) -> Voxels:
    """Average [N, 4] points (x, y, z, r) and their [N, 3] normals into at most `max_voxels` voxels."""
    device = points.device
    nz, ny, nx = grid.shape
    # Feature planes [7, N] (x, y, z, nx, ny, nz, r), contiguous: elementwise work on rows and
    # index_add_ along the last dimension are several times faster on CPU than over columns of 7.
    feats = torch.cat([points[:, :3].t(), normals.t(), points[:, 3:4].t()], dim=0)
    # Cells axis by axis, keys in int32 (a 1408 x 768 x 40 grid has 43M cells): sorting int32 keys
    # takes half the time of int64 ones on CPU.
    inside = torch.ones(points.shape[0], dtype=torch.bool, device=device)
    cell = []
    for axis, cells_along in enumerate((nx, ny, nz)):
        c = ((feats[axis] - grid.extent_min[axis]) / grid.voxel_size[axis]).floor_()
        inside &= (c >= 0) & (c < cells_along)
        cell.append(c.int())
    # Points outside the grid get a key past every cell: they form the last group, dropped below.
    key = torch.where(inside, (cell[2] * ny + cell[1]) * nx + cell[0], nz * ny * nx)
    keys, inverse, counts = torch.unique(key, sorted=True, return_inverse=True, return_counts=True)
    sums = torch.zeros((7, keys.shape[0]), dtype=points.dtype, device=device).index_add_(1, inverse, feats)
    features = sums / counts.to(points.dtype)
    n_cells = keys.shape[0] - int(not bool(inside.all()))  # every group but the outside one

    if n_cells > max_voxels:
        # One renumbering of the groups, -1 for the outside group and the voxels past the cap, maps
        # each point to its kept voxel in a single gather.
        kept = torch.zeros(keys.shape[0], dtype=torch.bool, device=device)
        kept[:n_cells] = _nearest(
            features[0, :n_cells] ** 2 + features[1, :n_cells] ** 2 + features[2, :n_cells] ** 2, max_voxels
        )
        index = kept.nonzero().squeeze(1)
        renumber = torch.full((keys.shape[0],), -1, dtype=inverse.dtype, device=device)
        renumber[index] = torch.arange(index.shape[0], dtype=inverse.dtype, device=device)
        inverse = renumber.index_select(0, inverse)
        keys, counts, features = (
            keys.index_select(0, index),
            counts.index_select(0, index),
            features.index_select(1, index),
        )
    else:
        keys, counts, features = keys[:n_cells], counts[:n_cells], features[:, :n_cells]
        inverse = torch.where(inverse < n_cells, inverse, -1)

    n_x, n_y, n_z = features[3:6]  # written out: norm(dim=0) over planes is a slow reduction on CPU
    features[3:6] /= (n_x * n_x + n_y * n_y + n_z * n_z).sqrt_().clamp_min_(1e-12)
    coords = torch.stack([keys // (ny * nx), (keys // nx) % ny, keys % nx], dim=1)
    return Voxels(features.t().contiguous(), coords, counts.int(), inverse)
