"""L_ra, the range alignment loss that teaches the confidences (paper Eq. 9):
mean_i M_ij (r(x_t^i) - r(x'_t^j))^2 - gamma log M_ij, with r the range |x|.

For a fixed residual d the term is smallest at M = gamma / d^2: matches whose ranges disagree
(moving objects, noise) are pushed to low confidence, and the log keeps M away from all-zero.
"""

from __future__ import annotations

import torch


def range_alignment_loss(
    points: torch.Tensor, moved: torch.Tensor, match: torch.Tensor, weights: torch.Tensor, gamma: float
) -> torch.Tensor:
    residual = points.norm(dim=1) - moved[match].norm(dim=1)
    return (weights * residual.square() - gamma * torch.log(weights.clamp_min(1e-6))).mean()
