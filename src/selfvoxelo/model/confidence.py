"""Correspondence-confidence decoder (Sec. 3.3): sparse transposed convs back to voxel resolution.

From the encoder's last level, each step is a SparseInverseConv3d (undoing the encoder's most
recent strided conv, so it lands on exactly that level's voxels), BN, ReLU, plus the encoder's
features at that level (a U-Net skip). A linear layer and a sigmoid then give one confidence in
(0, 1) per input voxel, in the voxel order of the input batch.
"""

from __future__ import annotations

import torch
from torch import nn

from ..config import ModelConfig
from .sparse import SparseInverseConv3d, SparseSequential, SparseTensor


class ConfidenceDecoder(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        c = cfg.encoder_channels
        self.up = nn.ModuleList(
            [
                SparseSequential(
                    SparseInverseConv3d(c_in, c_out, 3, bias=False), nn.BatchNorm1d(c_out), nn.ReLU(inplace=True)
                )
                for c_in, c_out in zip(c[::-1][:-1], c[::-1][1:])
            ]
        )
        self.out = nn.Linear(c[0], 1)

    def forward(self, levels: list[SparseTensor]) -> torch.Tensor:
        x = levels[-1]
        for up, skip in zip(self.up, levels[-2::-1]):
            x = up(x)
            x = x.replace_feature(x.features + skip.features)
        return torch.sigmoid(self.out(x.features)).squeeze(1)
