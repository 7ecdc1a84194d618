"""Sweep -> voxels: range-image normals (four-neighbour cross products) and voxel averaging.

`preprocess_sweep(points, cfg)` turns one [N, 4] sweep (x, y, z, r) into `Voxels`;
`voxelize_sweeps(sweeps, cfg, device)` gives the `VoxelBatch` the network takes. Vectorised torch:
the same code on CPU and CUDA.
"""

from __future__ import annotations

import numpy as np
import torch

from ..config import PreprocessConfig
from ..errors import SelfVoxeLOError
from .batch import VoxelBatch
from .normals import range_image_normals
from .range_image import RangeImage, project
from .voxelize import VoxelGrid, Voxels, voxelize

__all__ = [
    "RangeImage",
    "VoxelBatch",
    "VoxelGrid",
    "Voxels",
    "grid_of",
    "point_normals",
    "preprocess_sweep",
    "project",
    "range_image_normals",
    "voxelize",
    "voxelize_sweeps",
]


def grid_of(cfg: PreprocessConfig) -> VoxelGrid:
    return VoxelGrid(tuple(cfg.voxel_size), tuple(cfg.extent_min), cfg.grid_shape)


def point_normals(xyz: torch.Tensor, cfg: PreprocessConfig) -> torch.Tensor:
    """[N, 3] unit normals facing the sensor, zero where none is found."""
    if xyz.shape[0] == 0:
        return xyz.new_zeros((0, 3))
    image = project(xyz, cfg.range_rows, cfg.range_cols, cfg.fov_up_deg, cfg.fov_down_deg)
    return range_image_normals(xyz, image, cfg.normal_max_gap_m, cfg.normal_max_gap_rel, cfg.normal_reach)


def preprocess_sweep(points: torch.Tensor, cfg: PreprocessConfig) -> Voxels:
    """Normals, then voxel means, of one [N, 4] float32 sweep (x, y, z, r) in the LiDAR frame."""
    return voxelize(points, point_normals(points[:, :3], cfg), grid_of(cfg), cfg.max_voxels)


def as_tensor(points, device: torch.device | str) -> torch.Tensor:
    if points.ndim != 2 or points.shape[1] < 4:
        raise SelfVoxeLOError(
            f"a sweep must be an [N, 4] array (x, y, z, reflectance), got shape {tuple(points.shape)}"
        )
    if isinstance(points, np.ndarray):
        points = torch.from_numpy(np.ascontiguousarray(points[:, :4], dtype=np.float32))
    return points[:, :4].to(device=device, dtype=torch.float32)


def voxelize_sweeps(sweeps: list, cfg: PreprocessConfig, device: torch.device | str = "cpu") -> VoxelBatch:
    """A VoxelBatch of [N_i, 4] sweeps (NumPy arrays or tensors), computed on `device`."""
    voxels = [preprocess_sweep(as_tensor(s, device), cfg) for s in sweeps]
    return VoxelBatch.collate(voxels, grid_of(cfg))
