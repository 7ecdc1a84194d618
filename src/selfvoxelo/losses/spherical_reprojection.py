"""L_sr, the spherical reprojection loss (paper Eq. 2, with confidence Eq. 7), and L_eu, the
Euclidean nearest-neighbour loss it replaces in the ablation.

Both sum over the points x_t^i of P_t, each matched to its nearest neighbour x'_t^j in P'_t
(P_{t-1} moved by the predicted motion), weighted by M_ij = m_t^i m'_t^j.
"""

from __future__ import annotations

import torch


def spherical_reprojection_loss(points: torch.Tensor, moved: torch.Tensor, match: torch.Tensor,
                                weights: torch.Tensor | None = None) -> torch.Tensor:
    """-mean_i M_ij cos(x_t^i, x'_t^j): the angle between the two rays from the sensor.

    points [N, 3] = P_t; moved [M, 3] = P'_t; match [N] = j for each i; weights [N] = M_ij or None.
    """
    ray = points / points.norm(dim=1, keepdim=True).clamp_min(1e-6)
    partner = moved[match]
    ray_partner = partner / partner.norm(dim=1, keepdim=True).clamp_min(1e-6)
    cosine = (ray * ray_partner).sum(dim=1)
    if weights is not None:
        cosine = weights * cosine
    return -cosine.mean()


def euclidean_loss(points: torch.Tensor, moved: torch.Tensor, match: torch.Tensor,
                   weights: torch.Tensor | None = None) -> torch.Tensor:
    """mean_i M_ij |x_t^i - x'_t^j|: the nearest-neighbour distance, for the L_eu ablation."""
    distance = (points - moved[match]).norm(dim=1)
    if weights is not None:
        distance = weights * distance
    return distance.mean()
