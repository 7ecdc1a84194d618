"""Geometric feature encoder (Sec. 3.1): SECOND-style sparse 3D convolutions, then a BEV map.

Level 0 runs submanifold convs on the voxels; levels 1-3 each start with a stride-2 sparse conv
(8x down-sampling in all) followed by submanifold convs. The last level's z cells are folded into
channels (z * C + c) and a 1x1 conv mixes them into the sweep's bird's-eye-view map. That 1x1 conv
is computed on the active voxels and scattered into the map (`BEVProjection`), the same numbers
as a dense conv over the mostly empty folded grid at a fraction of its cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..config import ModelConfig
from ..preprocess import VoxelBatch
from .sparse import SparseConv3d, SparseSequential, SparseTensor, SubMConv3d
from .sparse.kernel_map import strided_output_shape

IN_FEATURES = 7  # x, y, z, nx, ny, nz, r


def subm_block(c_in: int, c_out: int) -> list[nn.Module]:
    return [SubMConv3d(c_in, c_out, 3, bias=False), nn.BatchNorm1d(c_out), nn.ReLU(inplace=True)]


def down_block(c_in: int, c_out: int) -> list[nn.Module]:
    return [SparseConv3d(c_in, c_out, 3, stride=2, padding=1, bias=False), nn.BatchNorm1d(c_out), nn.ReLU(inplace=True)]


def encoded_shape(grid_shape: tuple[int, int, int], levels: int = 3) -> tuple[int, int, int]:
    shape = grid_shape
    for _ in range(levels):
        shape = strided_output_shape(shape, (3, 3, 3), (2, 2, 2), (1, 1, 1))
    return shape


class BEVProjection(nn.Module):
    """conv1x1(fold_z(x)) for a SparseTensor x: weight[z] maps the features of the voxels at height z;
    contributions of a column add up. Returns [B, C_out, H, W] in channels-last memory."""

    def __init__(self, depth: int, c_in: int, c_out: int):
        super().__init__()
        self.depth, self.c_in, self.c_out = depth, c_in, c_out
        self.weight = nn.Parameter(torch.empty(depth, c_in, c_out))
        nn.init.uniform_(self.weight, -((3.0 / (depth * c_in)) ** 0.5), (3.0 / (depth * c_in)) ** 0.5)

    def forward(self, x: SparseTensor) -> torch.Tensor:
        D, H, W = x.spatial_shape
        if D != self.depth:
            raise ValueError(f"BEVProjection built for {self.depth} z cells, got {D}")
        n = x.features.shape[0]
        c = x.coords.long()
        # Every voxel through every height's weight, then the row of its own height: D x the
        # minimal work, but one matmul on a few thousand voxels.
        every = (x.features @ self.weight.permute(1, 0, 2).reshape(self.c_in, D * self.c_out)).view(n, D, self.c_out)
        own = every.gather(1, c[:, 1].view(n, 1, 1).expand(n, 1, self.c_out)).squeeze(1)
        column = (c[:, 0] * H + c[:, 2]) * W + c[:, 3]
        grid = own.new_zeros((x.batch_size * H * W, self.c_out)).index_add_(0, column, own)
        return grid.view(x.batch_size, H, W, self.c_out).permute(0, 3, 1, 2)


@dataclass
class Encoding:
    levels: list[SparseTensor]  # voxel features at strides 1, 2, 4, 8
    bev: torch.Tensor  # [B, bev_channels, H/8, W/8]


class VoxelEncoder(nn.Module):
    def __init__(self, cfg: ModelConfig, grid_shape: tuple[int, int, int]):
        super().__init__()
        c = cfg.encoder_channels
        self.input_scale = cfg.input_scale_m
        self.voxel_offsets = cfg.voxel_offsets
        level0 = subm_block(IN_FEATURES + (3 if cfg.voxel_offsets else 0), c[0])
        for _ in range(cfg.encoder_blocks - 1):
            level0 += subm_block(c[0], c[0])
        self.levels = nn.ModuleList([SparseSequential(*level0)])
        for c_in, c_out in zip(c[:-1], c[1:]):
            layers = down_block(c_in, c_out)
            for _ in range(cfg.encoder_blocks):
                layers += subm_block(c_out, c_out)
            self.levels.append(SparseSequential(*layers))
        depth = encoded_shape(grid_shape)[0]
        self.bev_projection = BEVProjection(depth, c[-1], cfg.bev_channels)
        self.bev_norm = nn.Sequential(nn.BatchNorm2d(cfg.bev_channels), nn.ReLU(inplace=True))

    def input_features(self, batch: VoxelBatch) -> torch.Tensor:
        scale = batch.features.new_tensor([1 / self.input_scale] * 3 + [1.0] * 4)
        features = batch.features * scale
        if not self.voxel_offsets:
            return features
        # Where the mean point sits inside its cell, in [-1, 1] per axis: a sub-voxel shift between
        # two sweeps shows in the first layer's input instead of in the third decimal of x / 10 m.
        size = batch.features.new_tensor(batch.grid.voxel_size)
        origin = batch.features.new_tensor(batch.grid.extent_min)
        centre = origin + (batch.coords[:, 1:].flip(-1).to(features.dtype) + 0.5) * size
        return torch.cat([features, 2.0 * (batch.points - centre) / size], dim=1)

    def forward(self, batch: VoxelBatch, dtype: torch.dtype = torch.float32) -> Encoding:
        """Levels 1-3 compute in `dtype` in eval mode. Level 0 stays float32: it reads the points'
        coordinates, which bfloat16 would round to 4 cm at 7 m from the sensor."""
        x = SparseTensor(self.input_features(batch), batch.coords, batch.grid.shape, batch.batch_size)
        levels = []
        for i, level in enumerate(self.levels):
            if i == 1 and not self.training:
                x = x.replace_feature(x.features.to(dtype))
            x = level(x)
            levels.append(x.replace_feature(x.features.float()))
        return Encoding(levels, self.bev_norm(self.bev_projection(levels[-1])))
