"""L_sr, the spherical reprojection loss (paper Eq. 2, with confidence Eq. 7), and L_eu, the
Euclidean nearest-neighbour loss it replaces in the ablation.

Both sum over the points x_t^i of P_t, each matched to its nearest neighbour x'_t^j in P'_t
(P_{t-1} moved by the predicted motion), weighted by M_ij = m_t^i m'_t^j.

L_sr is written as mean_i M_ij (1 - cos theta_ij) rather than the paper's -mean_i M_ij cos theta_ij.
For the motion the two are the same (they differ by -mean_i M_ij, which has no motion in it). For
the confidences they are not: the paper's form pays -1 for every unit of confidence, which would
hold every M near 1 whatever L_ra says (a match would need a range residual above 1 m to lose
confidence), and its -gamma log M term "to avoid the all-zero trivial prediction" only makes sense
if the other terms pull M down, as 1 - cos (a distance, zero when aligned) does.
"""

from __future__ import annotations

import torch


def spherical_reprojection_loss(
    points: torch.Tensor, moved: torch.Tensor, match: torch.Tensor, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """mean_i M_ij (1 - cos(x_t^i, x'_t^j)), cos of the angle between the two rays from the sensor.

    points [N, 3] = P_t; moved [M, 3] = P'_t; match [N] = j for each i; weights [N] = M_ij or None.
    """
    ray = points / points.norm(dim=1, keepdim=True).clamp_min(1e-6)
    partner = moved[match]
    ray_partner = partner / partner.norm(dim=1, keepdim=True).clamp_min(1e-6)
    distance = 1.0 - (ray * ray_partner).sum(dim=1)
    if weights is not None:
        distance = weights * distance
    return distance.mean()


def euclidean_loss(
    points: torch.Tensor, moved: torch.Tensor, match: torch.Tensor, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """mean_i M_ij |x_t^i - x'_t^j|: the nearest-neighbour distance, for the L_eu ablation."""
    distance = (points - moved[match]).norm(dim=1)
    if weights is not None:
        distance = weights * distance
    return distance.mean()
