"""Nearest-neighbour correspondences M(.) between two point sets.

Indices carry no gradient, so they are found on detached points: a k-d tree on the CPU and a
chunked brute-force search on CUDA, where it is fast. Distances are then computed in torch from
the indices, so they stay differentiable.

The CPU tree is small_gicp's (nanoflann; already the mapping back end's dependency) rather than
scipy's cKDTree, the first choice: it finds the same neighbours (a test) in less than half the
time, and L_tr's ICP queries the tree once per Gauss-Newton step (docs/findings.md).
"""

from __future__ import annotations

import numpy as np
import small_gicp
import torch

_CUDA_BLOCK = 1 << 26  # distances per block of queries: 256 MB of float32, whatever the reference's size
_CANDIDATES = 8  # nearest rows by cdist's rounded distances, re-ranked exactly


class NeighborIndex:
    """A search structure over fixed `reference` points [M, 3], queried many times (ICP iterations)."""

    def __init__(self, reference: torch.Tensor, brute_force: bool | None = None):
        """`brute_force` defaults to the reference being on CUDA (a test runs it on the CPU too)."""
        self.device = reference.device
        self.size = len(reference)
        self.reference, self.tree = None, None
        if self.size == 0:  # small_gicp crashes on an empty cloud; `query` finds nothing in one
            return
        if reference.is_cuda if brute_force is None else brute_force:
            self.reference = reference.detach().float()
        else:
            self.tree = small_gicp.KdTree(
                np.asarray(reference.detach().cpu(), dtype=np.float64), num_threads=torch.get_num_threads()
            )

    @torch.no_grad()
    def query(self, points: torch.Tensor, within: float = np.inf) -> tuple[torch.Tensor, torch.Tensor]:
        """(index [N] int64, found [N] bool): for each row of `points` [N, 3] its nearest reference
        row; `found` is False where none lies within `within` metres (the index is then 0)."""
        if self.size == 0 or len(points) == 0:
            nothing = torch.zeros(len(points), dtype=torch.long, device=self.device)
            return nothing, nothing.bool()
        if self.tree is None:
            index = torch.empty(len(points), dtype=torch.long, device=self.device)
            distance = torch.empty(len(points), dtype=torch.float32, device=self.device)
            queries = max(1, _CUDA_BLOCK // self.size)  # per block
            for start in range(0, len(points), queries):
                block = points[start : start + queries].detach().float()
                # cdist's fast form, |a|^2 + |b|^2 - 2ab, rounds by ~1e-3 m^2 in float32 at 70 m,
                # enough to reorder neighbours centimetres apart (its exact form is hundreds of
                # times slower on CUDA): it picks candidates, and exact differences choose among them.
                candidates = (
                    torch.cdist(block, self.reference)
                    .topk(min(_CANDIDATES, len(self.reference)), dim=1, largest=False)
                    .indices
                )
                exact = (block[:, None, :] - self.reference[candidates]).square().sum(dim=2)
                best, pick = exact.min(dim=1)
                rows = slice(start, start + len(block))
                distance[rows], index[rows] = best.sqrt(), candidates.gather(1, pick[:, None]).squeeze(1)
            found = distance < within
            return torch.where(found, index, 0), found
        index, squared = self.tree.batch_knn_search(
            np.asarray(points.detach().cpu(), dtype=np.float64), 1, num_threads=torch.get_num_threads()
        )
        found = squared[:, 0] < within * within  # NaN (a non-finite query) compares False: not found
        index = np.where(found, index[:, 0].astype(np.int64), 0)
        return torch.from_numpy(index).to(self.device), torch.from_numpy(found).to(self.device)


def nearest_neighbors(query: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """For each row of `query` [N, 3], the index of its nearest row of `reference` [M, 3]."""
    return NeighborIndex(reference).query(query)[0]
