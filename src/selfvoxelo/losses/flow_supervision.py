"""L_fs, deep flow supervision (paper Eq. 5): flow heads at several depths predict the scene flow
of their voxels, supervised by the flow the rectified ego-motion implies.

A static point seen at x in frame t was at R*^T (x - t*) in frame t-1, so its flow is
F* = x - R*^T (x - t*) = (I - R*)^T x + R*^T t*.
"""

from __future__ import annotations

import torch

from .uncertainty import UncertaintyWeight


def ego_motion_flow(centres: torch.Tensor, R_star: torch.Tensor, t_star: torch.Tensor) -> torch.Tensor:
    """F* of row points [M, 3] under one motion (R* [3, 3], t* [3]) or one per point ([M, 3, 3], [M, 3]).

    In row form (I - R*)^T x + R*^T t* is x - x R* + t* R*."""

    def times_R(v: torch.Tensor) -> torch.Tensor:
        return (v.unsqueeze(-2) @ R_star).squeeze(-2)

    return centres - times_R(centres) + times_R(t_star)


def deep_flow_supervision_loss(
    flows: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]],
    R_star: torch.Tensor,
    t_star: torch.Tensor,
    head_weights: list[float],
    u_alpha: UncertaintyWeight,
) -> torch.Tensor:
    """sum_h w_h u_alpha(mean_i |F_pred - F*|^2).

    `flows`: per head (centres [M, 3], batch index [M], predicted flow [M, 3]); R* [B, 3, 3], t* [B, 3].
    """
    if len(head_weights) < len(flows):
        raise ValueError(f"{len(flows)} flow heads but only {len(head_weights)} head weights")
    total = torch.zeros((), dtype=R_star.dtype, device=R_star.device)
    for (centres, batch, predicted), weight in zip(flows, head_weights):
        target = ego_motion_flow(centres, R_star[batch], t_star[batch])
        total = total + weight * u_alpha((predicted - target.detach()).square().sum(dim=1).mean())
    return total
