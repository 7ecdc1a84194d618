"""Scene-flow heads (Sec. 3.2, deep flow supervision) on the regression trunk's BEV maps.

A head is a 3x3 conv, BN, ReLU and a 1x1 conv to 3 channels: one 3D flow per BEV cell. Flows are
read at the cells the current sweep t occupies, and mean x_t - x_{t-1} for a point x_t there (the
paper's F(x_t)); the cell's centre is (cell centre x, cell centre y, mean z of the sweep's points
in the cell), so each flow has a 3D location for the flow loss.

Cell alignment: a stride-2, padding-1, 3x3 conv centres output cell j on input cell 2j, so a trunk
cell j at total stride F (8 from the encoder times 2 per trunk stage) is centred on voxel F * j; a
voxel p belongs to the cell j = round(p / F).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from ..preprocess import VoxelBatch


class Flow(NamedTuple):
    centres: torch.Tensor  # [M, 3] metres, LiDAR frame of sweep t
    batch_index: torch.Tensor  # [M] int64
    flow: torch.Tensor  # [M, 3] predicted x_t - x_{t-1}, metres


def occupied_cells(curr: VoxelBatch, stride: int, H: int, W: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The flow map cells (b * H + y) * W + x that the current sweep's voxels fall in, sorted, and
    each voxel's index into them: the order in which a head returns its flows."""
    c = curr.coords.long()
    jy = torch.div(c[:, 2] + stride // 2, stride, rounding_mode="floor").clamp_max(H - 1)
    jx = torch.div(c[:, 3] + stride // 2, stride, rounding_mode="floor").clamp_max(W - 1)
    return torch.unique((c[:, 0] * H + jy) * W + jx, sorted=True, return_inverse=True)


def head_body(c_in: int, hidden: int, c_out: int) -> nn.Sequential:
    """A head's layers on a BEV stage map: 3x3 conv, BN, ReLU, 1x1 conv to `c_out` channels a cell."""
    return nn.Sequential(
        nn.Conv2d(c_in, hidden, 3, 1, 1, bias=False),
        nn.BatchNorm2d(hidden),
        nn.ReLU(inplace=True),
        nn.Conv2d(hidden, c_out, 1),
    )


class FlowHead(nn.Module):
    def __init__(self, c_in: int, hidden: int):
        super().__init__()
        self.body = head_body(c_in, hidden, 3)

    def forward(self, stage_map: torch.Tensor, curr: VoxelBatch, stride: int) -> Flow:
        flow_map = self.body(stage_map)  # [B, 3, H, W]
        H, W = flow_map.shape[2:]
        cells, inverse = occupied_cells(curr, stride, H, W)
        weight = curr.counts.to(curr.features.dtype)  # a voxel mean stands for `count` points
        z_sum = weight.new_zeros(cells.shape[0]).index_add_(0, inverse, weight * curr.points[:, 2])
        n_sum = weight.new_zeros(cells.shape[0]).index_add_(0, inverse, weight)
        b, y, x = cells // (H * W), (cells // W) % H, cells % W
        size, origin = curr.grid.voxel_size, curr.grid.extent_min
        centres = torch.stack(
            [origin[0] + (x * stride + 0.5) * size[0], origin[1] + (y * stride + 0.5) * size[1], z_sum / n_sum], dim=1
        ).to(weight.dtype)
        flow = flow_map.permute(0, 2, 3, 1).reshape(-1, 3)[cells]
        return Flow(centres, b, flow)
