"""Homoscedastic uncertainty weighting u(l) = exp(-s) l + s with a learnable s (Kendall et al.),
used by L_tr (s = alpha for translation, beta for rotation) and L_fs (alpha)."""

from __future__ import annotations

import torch
from torch import nn


class UncertaintyWeight(nn.Module):
    def __init__(self, initial: float = 0.0):
        super().__init__()
        self.s = nn.Parameter(torch.tensor(float(initial)))

    def forward(self, loss: torch.Tensor) -> torch.Tensor:
        return torch.exp(-self.s) * loss + self.s
