"""Nearest-neighbour correspondences M(.) between two point sets.

Indices carry no gradient, so they are found on detached points: a k-d tree on the CPU
(scipy cKDTree, all cores; 30k x 30k in ~24 ms here against ~1.9 s brute force in torch) and a
chunked brute-force search on CUDA, where it is fast. Distances are then computed in torch from
the indices, so they stay differentiable.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

_CUDA_CHUNK = 8192


@torch.no_grad()
def nearest_neighbors(query: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """For each row of `query` [N, 3], the index of its nearest row of `reference` [M, 3] (int64, same device)."""
    if query.is_cuda:
        out = torch.empty(len(query), dtype=torch.long, device=query.device)
        ref = reference.detach().float()
        for start in range(0, len(query), _CUDA_CHUNK):
            block = query[start:start + _CUDA_CHUNK].detach().float()
            out[start:start + len(block)] = torch.cdist(block, ref).argmin(dim=1)
        return out
    tree = cKDTree(np.asarray(reference.detach().cpu(), dtype=np.float64))
    _, index = tree.query(np.asarray(query.detach().cpu(), dtype=np.float64), k=1, workers=-1)
    return torch.from_numpy(index.astype(np.int64))
