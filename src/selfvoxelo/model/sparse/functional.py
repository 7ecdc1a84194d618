"""Gather-GEMM-scatter sparse convolution as one autograd Function.

out[o] = sum over pairs (i, o, k) of x[i] @ W[k]. Forward and backward loop over the kernel map's
segments (one offset, at most CHUNK_ROWS pairs each): index_select -> matmul -> index_add_. The
backward recomputes the gathers rather than keeping them from the forward (they would cost
pairs x channels floats per layer). Every accumulation goes through index_add_, which is exact and
race-free at any thread count (the fault found in spconv's CPU build).
"""

from __future__ import annotations

import torch

from .kernel_map import KernelMap


def _accumulate(out: torch.Tensor, source: torch.Tensor, weight: torch.Tensor, gather: torch.Tensor,
                scatter: torch.Tensor, kmap: KernelMap, transpose_weight: bool) -> torch.Tensor:
    """out[scatter] += source[gather] @ W[k] (or W[k]^T) over every segment of the map."""
    if kmap.identity_offset is not None:  # the centre offset pairs every row with itself
        k = kmap.identity_offset
        out.addmm_(source, weight[k].t() if transpose_weight else weight[k])
    for k, start, end in kmap.segments:
        w = weight[k].t() if transpose_weight else weight[k]
        rows = source.index_select(0, gather[start:end])
        out.index_add_(0, scatter[start:end], rows @ w)
    return out


class SparseConvFunction(torch.autograd.Function):
    @staticmethod
    def forward(ctx, features: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
        ctx.save_for_backward(features, weight)
        ctx.kmap = kmap
        out = features.new_zeros((kmap.n_out, weight.shape[2]))
        return _accumulate(out, features, weight, kmap.in_index, kmap.out_index, kmap, False)

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        features, weight = ctx.saved_tensors
        kmap: KernelMap = ctx.kmap
        grad_out = grad_out.contiguous()
        need_x, need_w = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        grad_features = features.new_zeros(features.shape) if need_x else None
        grad_weight = torch.zeros_like(weight) if need_w else None
        k = kmap.identity_offset
        if k is not None:
            if need_x:
                grad_features.addmm_(grad_out, weight[k].t())
            if need_w:
                grad_weight[k].addmm_(features.t(), grad_out)
        # One gather of grad_out per segment serves both gradients.
        for k, start, end in kmap.segments:
            g = grad_out.index_select(0, kmap.out_index[start:end])
            if need_x:
                grad_features.index_add_(0, kmap.in_index[start:end], g @ weight[k].t())
            if need_w:
                grad_weight[k].addmm_(features.index_select(0, kmap.in_index[start:end]).t(), g)
        return grad_features, grad_weight, None


def sparse_conv(features: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    """[n_out, C_out] = sum over the map's pairs of features[in] @ weight[k]; weight is [K, C_in, C_out]."""
    return SparseConvFunction.apply(features, weight, kmap)
