"""The network and its self-supervised loss as one module: what DistributedDataParallel wraps
(the loss holds learnable uncertainty weights, which must be synchronised like the weights)."""

from __future__ import annotations

import torch
from torch import nn

from ..losses import PairInputs, SelfSupervisedLoss
from ..model.network import NetOutput, SelfVoxeLONet
from ..preprocess import VoxelBatch


def pair_inputs(prev: VoxelBatch, curr: VoxelBatch, out: NetOutput) -> list[PairInputs]:
    """Split a batch of B pairs into the per-pair tensors the losses take."""
    pairs = []
    for b, (sp, sc) in enumerate(zip(prev.sweep_slices(), curr.sweep_slices())):
        pairs.append(PairInputs(prev.points[sp], curr.points[sc], curr.normals[sc], out.confidence_prev[sp],
                                out.confidence_curr[sc], out.rotation[b], out.translation[b]))
    return pairs


class SelfSupervisedModel(nn.Module):
    def __init__(self, net: SelfVoxeLONet, loss: SelfSupervisedLoss):
        super().__init__()
        self.net = net
        self.loss = loss

    def forward(self, prev: VoxelBatch, curr: VoxelBatch) -> dict[str, torch.Tensor]:
        out = self.net(prev, curr)
        flows = [(f.centres, f.batch_index, f.flow) for f in out.flows]
        return self.loss(pair_inputs(prev, curr, out), flows)
