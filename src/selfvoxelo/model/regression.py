"""Ego-motion regression (Sec. 3.2): BEV(t-1) and BEV(t) concatenated by channel -> stride-2 ResNet
stages -> global average pooling -> fully connected -> unit quaternion
(w >= 0) and translation.

The motion maps points of sweep t-1 into sweep t: x_t = R x_{t-1} + t (paper Eq. 1), LiDAR frame.
The last layer starts near the identity motion (weights of std 1e-3, bias q = (1, 0, 0, 0), t = 0).

The paper says only "ResNet blocks followed by fully connected layers": here each stage is a
stride-2 ResNet stage, then global average pooling and one hidden layer. `bev_coordinates` adds
each cell's x and y in [-1, 1] as two channels.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..config import ModelConfig
from ..geometry.torch_ops import normalize_quaternion, quat_to_matrix


class BasicBlock(nn.Module):
    """ResNet basic block (He et al.): two 3x3 convs and a shortcut."""

    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
            nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False),
            nn.BatchNorm2d(c_out),
        )
        self.shortcut = (
            nn.Identity()
            if stride == 1 and c_in == c_out
            else nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.body(x) + self.shortcut(x))


@dataclass
class Motion:
    quaternion: torch.Tensor  # [B, 4] unit, (w, x, y, z), w >= 0
    translation: torch.Tensor  # [B, 3] metres
    rotation: torch.Tensor  # [B, 3, 3]
    stage_maps: list[torch.Tensor]  # trunk feature maps, one per stage


class MotionRegressor(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.coordinates = cfg.bev_coordinates
        stages, c_in = [], 2 * cfg.bev_channels + (2 if cfg.bev_coordinates else 0)
        for c_out in cfg.trunk_channels:
            blocks = [BasicBlock(c_in, c_out, 2)] + [BasicBlock(c_out, c_out, 1) for _ in range(cfg.trunk_blocks - 1)]
            stages.append(nn.Sequential(*blocks))
            c_in = c_out
        self.stages = nn.ModuleList(stages)
        self.pool = nn.AdaptiveAvgPool2d((1, 1))
        self.head = nn.Sequential(
            nn.Linear(c_in, cfg.fc_channels),
            nn.ReLU(inplace=True),
            nn.Linear(cfg.fc_channels, 7),
        )
        last = self.head[-1]
        nn.init.normal_(last.weight, std=1e-3)
        with torch.no_grad():
            last.bias.copy_(torch.tensor([1.0, 0, 0, 0, 0, 0, 0]))

    def forward(self, bev_prev: torch.Tensor, bev_curr: torch.Tensor) -> Motion:
        x = torch.cat([bev_prev, bev_curr], dim=1)
        if self.coordinates:
            b, _, h, w = x.shape
            ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype).view(1, 1, h, 1).expand(b, 1, h, w)
            xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype).view(1, 1, 1, w).expand(b, 1, h, w)
            x = torch.cat([x, xs, ys], dim=1)
        maps = []
        for stage in self.stages:
            x = stage(x)
            maps.append(x)
        out = self.head(self.pool(x).flatten(1))
        q = normalize_quaternion(out[:, :4])
        return Motion(q, out[:, 4:], quat_to_matrix(q), maps)
