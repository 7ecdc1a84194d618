"""SelfVoxeLONet: encoder, ego-motion regression, confidence decoder and flow heads together.

`net(prev, curr)` takes two VoxelBatches of B sweeps each (pair i = prev sweep i, curr sweep i)
and returns a NetOutput. Both sweeps go through the encoder as one batch of 2B (one set of kernel
maps, larger matmuls). `encode`, `regress` and `flows` are the parts, for a caller that keeps a
sweep's encoding for the next pair. The network only computes: how odometry reads it (passes,
mirrored and backwards readings, the flow fit) is `selfvoxelo.inference`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..config import Config
from ..preprocess import VoxelBatch
from .confidence import ConfidenceDecoder
from .encoder import Encoding, VoxelEncoder
from .flow import Flow, FlowHead
from .regression import Motion, MotionRegressor
from .sparse import set_backend

ENCODER_STRIDE = 8


@dataclass
class NetOutput:
    quaternion: torch.Tensor  # [B, 4] unit (w, x, y, z), w >= 0
    translation: torch.Tensor  # [B, 3] metres: x_t = R x_{t-1} + t
    rotation: torch.Tensor  # [B, 3, 3]
    confidence_prev: torch.Tensor  # [V_prev] in (0, 1), aligned with prev's voxels
    confidence_curr: torch.Tensor  # [V_curr] in (0, 1), aligned with curr's voxels
    flows: list[Flow]  # one per flow head, at the cells curr occupies


def stack_pair(prev: VoxelBatch, curr: VoxelBatch) -> VoxelBatch:
    """One batch of 2B sweeps: prev's sweeps first, then curr's (batch index + B)."""
    if prev.batch_size != curr.batch_size or prev.grid != curr.grid:
        raise ValueError("prev and curr must hold the same number of sweeps on the same grid")
    shifted = curr.coords.clone()
    shifted[:, 0] += prev.batch_size
    return VoxelBatch(
        torch.cat([prev.features, curr.features]),
        torch.cat([prev.coords, shifted]),
        torch.cat([prev.counts, curr.counts]),
        2 * prev.batch_size,
        prev.grid,
    )


class SelfVoxeLONet(nn.Module):
    def __init__(self, config: Config):
        super().__init__()
        self.config = config
        cfg = config.model
        self.encoder = VoxelEncoder(cfg, config.preprocess.grid_shape)
        self.regressor = MotionRegressor(cfg)
        self.decoder = ConfidenceDecoder(cfg)
        self.flow_stages = tuple(cfg.flow_stages)
        self.flow_heads = nn.ModuleList(
            [FlowHead(cfg.trunk_channels[s], cfg.flow_head_channels) for s in self.flow_stages]
        )
        set_backend(self, cfg.sparse_backend)

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def encode(self, batch: VoxelBatch, dtype: torch.dtype = torch.float32) -> Encoding:
        """The sweeps' encoding; in eval mode the encoder's levels 1-3 compute in `dtype`."""
        return self.encoder(batch, dtype)

    def regress(self, bev_prev: torch.Tensor, bev_curr: torch.Tensor) -> Motion:
        return self.regressor(bev_prev, bev_curr)

    def forward(self, prev: VoxelBatch, curr: VoxelBatch) -> NetOutput:
        B = prev.batch_size
        both = self.encode(stack_pair(prev, curr))
        motion = self.regress(both.bev[:B], both.bev[B:])
        confidence = self.decoder(both.levels)
        n_prev = prev.features.shape[0]
        flows = self.flows(motion, curr)
        return NetOutput(
            motion.quaternion, motion.translation, motion.rotation, confidence[:n_prev], confidence[n_prev:], flows
        )

    def flows(self, motion: Motion, curr: VoxelBatch) -> list[Flow]:
        return [
            head(motion.stage_maps[s], curr, ENCODER_STRIDE * 2 ** (s + 1))
            for head, s in zip(self.flow_heads, self.flow_stages)
        ]
