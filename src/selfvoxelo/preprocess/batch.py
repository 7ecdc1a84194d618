"""VoxelBatch: the voxels of B sweeps, as the network and the losses take them."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .voxelize import VoxelGrid, Voxels


@dataclass(frozen=True)
class VoxelBatch:
    """Voxels of `batch_size` sweeps, grouped by sweep in order and sorted by cell within one.

    `features` [V, 7] are the voxel means [x, y, z, nx, ny, nz, r] (LiDAR frame, metres): `points`
    is the paper's P_t, `normals` their unit normals (zero where no normal was found).
    """

    features: torch.Tensor   # [V, 7] float32
    coords: torch.Tensor     # [V, 4] int32 (batch, z, y, x)
    counts: torch.Tensor     # [V] int32 points per voxel
    batch_size: int
    grid: VoxelGrid

    @property
    def points(self) -> torch.Tensor:
        return self.features[:, :3]

    @property
    def normals(self) -> torch.Tensor:
        return self.features[:, 3:6]

    @property
    def reflectance(self) -> torch.Tensor:
        return self.features[:, 6]

    @property
    def batch_index(self) -> torch.Tensor:
        return self.coords[:, 0].long()

    @property
    def device(self) -> torch.device:
        return self.features.device

    def sweep_slices(self) -> list[slice]:
        """The rows of each sweep (voxels are grouped by sweep)."""
        ends = torch.bincount(self.batch_index, minlength=self.batch_size).cumsum(0).tolist()
        return [slice(a, b) for a, b in zip([0] + ends[:-1], ends)]

    def to(self, device: torch.device | str) -> "VoxelBatch":
        return VoxelBatch(self.features.to(device), self.coords.to(device), self.counts.to(device),
                          self.batch_size, self.grid)

    @staticmethod
    def collate(sweeps: list[Voxels], grid: VoxelGrid) -> "VoxelBatch":
        coords = [torch.cat([torch.full_like(v.coords[:, :1], b), v.coords], dim=1) for b, v in enumerate(sweeps)]
        return VoxelBatch(torch.cat([v.features for v in sweeps]), torch.cat(coords),
                          torch.cat([v.counts for v in sweeps]), len(sweeps), grid)
