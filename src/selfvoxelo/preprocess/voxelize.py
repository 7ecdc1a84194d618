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

    def centres(self, coords: torch.Tensor) -> torch.Tensor:
        """Metric centres [M, 3] (x, y, z) of cells given as [M, 3] (z, y, x) integer coords."""
        xyz = coords.flip(-1).to(torch.float32) + 0.5
        size = torch.tensor(self.voxel_size, dtype=torch.float32, device=coords.device)
        origin = torch.tensor(self.extent_min, dtype=torch.float32, device=coords.device)
        return origin + xyz * size


@dataclass(frozen=True)
class Voxels:
    features: torch.Tensor     # [V, 7] float32 mean [x, y, z, nx, ny, nz, r]
    coords: torch.Tensor       # [V, 3] int32 cell (z, y, x), sorted
    counts: torch.Tensor       # [V] int32 points per voxel
    point_voxel: torch.Tensor  # [N] int64 voxel of each input point, -1 outside the grid or dropped


def voxelize(points: torch.Tensor, normals: torch.Tensor, grid: VoxelGrid, max_voxels: int) -> Voxels:
    """Average [N, 4] points (x, y, z, r) and their [N, 3] normals into at most `max_voxels` voxels."""
    device = points.device
    size = torch.tensor(grid.voxel_size, dtype=points.dtype, device=device)
    origin = torch.tensor(grid.extent_min, dtype=points.dtype, device=device)
    cell = ((points[:, :3] - origin) / size).floor().long()                      # [N, 3] (x, y, z)
    nz, ny, nx = grid.shape
    limits = torch.tensor([nx, ny, nz], device=device)
    inside = ((cell >= 0) & (cell < limits)).all(1)
    key = (cell[:, 2] * ny + cell[:, 1]) * nx + cell[:, 0]
    inside_index = torch.nonzero(inside).squeeze(1)
    keys, inverse, counts = torch.unique(key[inside_index], sorted=True, return_inverse=True, return_counts=True)
    feats = torch.cat([points[inside_index, :3], normals[inside_index], points[inside_index, 3:4]], dim=1)
    sums = torch.zeros((keys.shape[0], 7), dtype=points.dtype, device=device).index_add_(0, inverse, feats)
    features = sums / counts.unsqueeze(1).to(points.dtype)

    if keys.shape[0] > max_voxels:
        # Nearest first; a stable sort on range (keys are already in cell order) breaks ties by cell.
        order = torch.sort((features[:, :3] ** 2).sum(1), stable=True).indices
        kept = torch.sort(order[:max_voxels]).values
        renumber = torch.full((keys.shape[0],), -1, dtype=torch.long, device=device)
        renumber[kept] = torch.arange(kept.shape[0], device=device)
        keys, counts, features, inverse = keys[kept], counts[kept], features[kept], renumber[inverse]

    normal = features[:, 3:6]
    features[:, 3:6] = normal / normal.norm(dim=1, keepdim=True).clamp_min(1e-12)
    coords = torch.stack([keys // (ny * nx), (keys // nx) % ny, keys % nx], dim=1).int()
    point_voxel = torch.full((points.shape[0],), -1, dtype=torch.long, device=device)
    point_voxel[inside_index] = inverse
    return Voxels(features, coords, counts.int(), point_voxel)
