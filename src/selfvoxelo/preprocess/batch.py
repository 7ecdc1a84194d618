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

    features: torch.Tensor  # [V, 7] float32
    coords: torch.Tensor  # [V, 4] int32 (batch, z, y, x)
    counts: torch.Tensor  # [V] int32 points per voxel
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

    def sweep(self, index: int) -> VoxelBatch:
        """A batch of the one sweep `index`."""
        rows = self.sweep_slices()[index]
        coords = self.coords[rows].clone()
        coords[:, 0] = 0
        return VoxelBatch(self.features[rows], coords, self.counts[rows], 1, self.grid)

    def mirrored_y(self) -> VoxelBatch:
        """The voxels of the sweeps' mirror images (y -> -y), each voxel the mirror of one of these,
        re-sorted by cell. Mirroring the voxels rather than the points costs no second voxelisation
        and mirrors exactly: the voxels of mirrored points differ where a point lies on a cell
        border or the range image's columns do not mirror. The grid must be symmetric about y = 0."""
        nz, ny, nx = self.grid.shape
        size, low = self.grid.voxel_size[1], self.grid.extent_min[1]
        if abs(2 * low + ny * size) > 1e-6 * size:
            raise ValueError(
                f"the grid's y extent ({low:g}..{low + ny * size:g} m) is not symmetric "
                "about y = 0, so its voxels have no mirror image in it"
            )
        coords = self.coords.clone()
        coords[:, 2] = ny - 1 - coords[:, 2]
        key = ((coords[:, 0].long() * nz + coords[:, 1]) * ny + coords[:, 2]) * nx + coords[:, 3]
        order = torch.argsort(key)
        features = self.features[order] * self.features.new_tensor([1, -1, 1, 1, -1, 1, 1])
        return VoxelBatch(features, coords[order], self.counts[order], self.batch_size, self.grid)

    def to(self, device: torch.device | str) -> VoxelBatch:
        return VoxelBatch(
            self.features.to(device), self.coords.to(device), self.counts.to(device), self.batch_size, self.grid
        )

    @staticmethod
    def collate(sweeps: list[Voxels], grid: VoxelGrid) -> VoxelBatch:
        coords = [torch.cat([torch.full_like(v.coords[:, :1], b), v.coords], dim=1) for b, v in enumerate(sweeps)]
        return VoxelBatch(
            torch.cat([v.features for v in sweeps]),
            torch.cat(coords),
            torch.cat([v.counts for v in sweeps]),
            len(sweeps),
            grid,
        )
