"""The network and its self-supervised loss as one module: what DistributedDataParallel wraps
(the loss holds learnable uncertainty weights, which must be synchronised like the weights).

The losses score the regression head's motion (the paper), or with `loss.motion: flow_fit` the
rigid fit to the flow heads (model/flow_fit.py), whose gradient then reaches the flows through
the fit: a yaw that each cell alone sees too faintly is judged on the evidence of all of them
(the idea; measured on the training benchmark it changed the speed more than the yaw,
docs/training_experiments.md)."""

from __future__ import annotations

import torch
from torch import nn

from ..losses import PairInputs, SelfSupervisedLoss
from ..model.flow_fit import motion_from_flows
from ..model.network import NetOutput, SelfVoxeLONet
from ..preprocess import VoxelBatch


def pair_inputs(prev: VoxelBatch, curr: VoxelBatch, out: NetOutput, rotation: torch.Tensor,
                translation: torch.Tensor) -> list[PairInputs]:
    """Split a batch of B pairs, and their motions [B, 3, 3], [B, 3], into the per-pair tensors the
    losses take."""
    pairs = []
    for b, (sp, sc) in enumerate(zip(prev.sweep_slices(), curr.sweep_slices())):
        pairs.append(PairInputs(prev.points[sp], curr.points[sc], curr.normals[sc], out.confidence_prev[sp],
                                out.confidence_curr[sc], rotation[b], translation[b]))
    return pairs


class SelfSupervisedModel(nn.Module):
    def __init__(self, net: SelfVoxeLONet, loss: SelfSupervisedLoss):
        super().__init__()
        self.net = net
        self.loss = loss

    def forward(self, prev: VoxelBatch, curr: VoxelBatch) -> dict[str, torch.Tensor]:
        out = self.net(prev, curr)
        if self.loss.config.motion == "flow_fit":
            rotation, translation = motion_from_flows(out.flows, prev.batch_size)
        else:
            rotation, translation = out.rotation, out.translation
        flows = [(f.centres, f.batch_index, f.flow) for f in out.flows]
        return self.loss(pair_inputs(prev, curr, out, rotation, translation), flows)
