"""The network and its self-supervised loss as one module: what DistributedDataParallel wraps
(the loss holds learnable uncertainty weights, which must be synchronised like the weights).

The losses score the regression head's motion (the paper), or with `loss.motion: flow_fit` the
rigid fit to the flow heads (model/flow_fit.py), whose gradient then reaches the flows through
the fit: a yaw that each cell alone sees too faintly is judged on the evidence of all of them
(the idea; how it did is in docs/lab/training_experiments.md)."""

from __future__ import annotations

import torch
from torch import nn

from ..losses import PairInputs, SelfSupervisedLoss
from ..model.flow_fit import motion_from_flows
from ..model.network import NetOutput, SelfVoxeLONet
from ..preprocess import VoxelBatch


def pair_inputs(
    prev: VoxelBatch,
    curr: VoxelBatch,
    confidence_prev: torch.Tensor,
    confidence_curr: torch.Tensor,
    rotation: torch.Tensor,
    translation: torch.Tensor,
    teacher: torch.Tensor | None = None,
) -> list[PairInputs]:
    """Split a batch of B pairs, their voxels' confidences, their motions [B, 3, 3], [B, 3] and the
    teacher's motions [B, 4, 4] (or None), into the per-pair tensors the losses take."""
    pairs = []
    for b, (sp, sc) in enumerate(zip(prev.sweep_slices(), curr.sweep_slices())):
        pairs.append(
            PairInputs(
                prev.points[sp],
                curr.points[sc],
                curr.normals[sc],
                confidence_prev[sp],
                confidence_curr[sc],
                rotation[b],
                translation[b],
                None if teacher is None else teacher[b],
            )
        )
    return pairs


def scored_motion(out: NetOutput, motion: str, batch_size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The motion the losses score (`loss.motion`): the regression head's, or the flow fit's."""
    if motion == "flow_fit":
        return motion_from_flows(out.flows, batch_size)
    return out.rotation, out.translation


class SelfSupervisedModel(nn.Module):
    def __init__(self, net: SelfVoxeLONet, loss: SelfSupervisedLoss):
        super().__init__()
        self.net = net
        self.loss = loss

    def forward(
        self, prev: VoxelBatch, curr: VoxelBatch, teacher: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        out = self.net(prev, curr)
        rotation, translation = scored_motion(out, self.loss.config.motion, prev.batch_size)
        flows = [(f.centres, f.batch_index, f.flow) for f in out.flows]
        pairs = pair_inputs(prev, curr, out.confidence_prev, out.confidence_curr, rotation, translation, teacher)
        return self.loss(pairs, flows)
