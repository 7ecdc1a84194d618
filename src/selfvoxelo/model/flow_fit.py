"""Motion read from the flow heads: a weighted least-squares rigid fit (Kabsch) to their flows.

A flow head predicts, at each BEV cell of sweep t, where its points were in sweep t-1
(x_{t-1} = x_t - F(x_t)). The rigid motion closest to those pairs is x_t = R x_{t-1} + t, the
same motion the regression head outputs. Why read it this way: a yaw moves every cell by a
different vector, which one conv sees locally as a small translation, while the pooled regression
head has to learn a position-weighted sum to find it. With the same weights the fit reads the
motion better than the regression head (docs/findings.md).

`flow_fit_planar` fits a yaw and a translation only, pitch and roll held at zero: a ground
vehicle's pitch and roll change little between sweeps, and a BEV flow head measures them poorly,
for they are a flow that changes with a point's height and a head has one flow for its whole
column (docs/findings.md; the figures in docs/lab/training_experiments.md).

Every head gets the same total weight (its cells equally within it), so the many fine cells do
not drown the coarse head; the fit is batched over the pairs of a batch.

With `robust_m` (`inference.flow_fit_robust_m`; training fits plainly) the fit is then
reweighted a few times, each cell by 1 / (1 + (r / robust_m)^2) of its residual r from the motion
found so far (a Cauchy loss): a cell on a moving car, or one a head guessed badly, counts less.
"""

from __future__ import annotations

import torch

from .flow import Flow


def _moments(
    source: torch.Tensor, target: torch.Tensor, weight: torch.Tensor, batch_index: torch.Tensor, batch_size: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per batch item: the weighted means of source and target [B, 3] and the weighted
    cross-covariance sum w a b^T [B, 3, 3] of the centred points a, b."""

    def weighted_sum(values: torch.Tensor) -> torch.Tensor:
        out = values.new_zeros((batch_size,) + values.shape[1:])
        return out.index_add_(0, batch_index, values * weight.view(-1, *([1] * (values.dim() - 1))))

    source_mean, target_mean = weighted_sum(source), weighted_sum(target)
    a, b = source - source_mean[batch_index], target - target_mean[batch_index]
    return source_mean, target_mean, weighted_sum(a.unsqueeze(2) * b.unsqueeze(1))


def rigid_fit(
    source: torch.Tensor, target: torch.Tensor, weight: torch.Tensor, batch_index: torch.Tensor, batch_size: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """(R [B, 3, 3], t [B, 3]) minimising sum w |R source + t - target|^2 per batch item; the weights
    of an item must sum to 1 (each item needs at least 3 non-collinear points)."""
    source_mean, target_mean, cross = _moments(source, target, weight, batch_index, batch_size)
    U, _, Vh = torch.linalg.svd(cross)
    V = Vh.transpose(1, 2)
    # a reflection is never a motion: flip the weakest axis when det(V U^T) < 0
    sign = torch.det(V @ U.transpose(1, 2)).sign()
    D = torch.diag_embed(torch.stack([torch.ones_like(sign), torch.ones_like(sign), sign], dim=1))
    R = V @ D @ U.transpose(1, 2)
    t = target_mean - (R @ source_mean.unsqueeze(2)).squeeze(2)
    return R, t


def planar_fit(
    source: torch.Tensor, target: torch.Tensor, weight: torch.Tensor, batch_index: torch.Tensor, batch_size: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """As `rigid_fit`, with R a rotation about z: the 2D Kabsch angle of the centred x, y
    (atan2 of sum w (a_x b_y - a_y b_x) over sum w (a_x b_x + a_y b_y)), and the translation that
    maps the weighted mean onto the target's (z included)."""
    source_mean, target_mean, cross = _moments(source, target, weight, batch_index, batch_size)
    yaw = torch.atan2(cross[:, 0, 1] - cross[:, 1, 0], cross[:, 0, 0] + cross[:, 1, 1])
    c, s, zero, one = torch.cos(yaw), torch.sin(yaw), torch.zeros_like(yaw), torch.ones_like(yaw)
    R = torch.stack([c, -s, zero, s, c, zero, zero, zero, one], 1).view(batch_size, 3, 3)
    t = target_mean - (R @ source_mean.unsqueeze(2)).squeeze(2)
    return R, t


def motion_from_flows(
    flows: list[Flow],
    batch_size: int,
    planar: bool = False,
    robust_m: float = 0.0,
    reweightings: int = 3,
    cell_weights: list[torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(R [B, 3, 3], t [B, 3]), x_t = R x_{t-1} + t, fitted to the cells of all flow heads (with
    `planar`, a yaw and a translation only; with `robust_m` > 0, `reweightings` Cauchy refits).
    `cell_weights`, one [M] tensor per head, weigh its cells relative to one another (alike by
    default); each head keeps the same total weight either way."""
    weights = []
    for i, flow in enumerate(flows):
        cell = torch.ones_like(flow.flow[:, 0]) if cell_weights is None else cell_weights[i]
        total = cell.new_zeros(batch_size).index_add_(0, flow.batch_index, cell)
        weights.append(cell / (len(flows) * total[flow.batch_index]))
    weight, batch_index = torch.cat(weights), torch.cat([f.batch_index for f in flows])
    centres = torch.cat([f.centres for f in flows])
    moved_back = centres - torch.cat([f.flow for f in flows])
    fit = planar_fit if planar else rigid_fit
    R, t = fit(moved_back, centres, weight, batch_index, batch_size)
    for _ in range(reweightings if robust_m > 0 else 0):
        residual = torch.einsum("nij,nj->ni", R[batch_index], moved_back) + t[batch_index] - centres
        # a planar fit leaves out the heights, which a BEV head measures poorly
        r = residual[:, :2].norm(dim=1) if planar else residual.norm(dim=1)
        robust = weight / (1.0 + (r / robust_m) ** 2)
        total = robust.new_zeros(batch_size).index_add_(0, batch_index, robust)
        R, t = fit(moved_back, centres, robust / total[batch_index], batch_index, batch_size)
    return R, t
