"""Sparse convolution as one autograd Function, out[o] = sum over the map's pairs (i, o, k) of
x[i] @ W[k], in either of two ways.

Gather-GEMM-scatter (any map): forward and backward loop over the kernel map's segments (one
offset, at most CHUNK_ROWS pairs each on CPU): index_select -> matmul -> index_add_. Every
accumulation goes through index_add_, which on CPU is exact and race-free at any thread count
(spconv's CPU build is not: docs/findings.md); on CUDA it adds by atomics, so sums may differ in
their last bits from run to run.

Gather-GEMM (submanifold maps of narrow layers; every map in bfloat16): each output row's K
inputs are gathered side by side from the full neighbour table (empty slots read a zero row) and
multiplied by the weight as one [K * C_in, C_out] matrix, a block of rows at a time. It multiplies
the empty slots too, but has no scatter and one matmul per block instead of one per offset. That
wins while the channels are few (`GATHER_MAX_CHANNELS`), and at any width in bfloat16, whose
matmuls are fast on CPUs with AMX while gathers and scatters are not. Its sums are float32 inside
the matmul, where index_add_ in bfloat16 would round after every offset. The gradient of the input
is the same gather over the transposed map's table; a submanifold map is its own transpose with
the offsets reversed (o reads i through offset k exactly when i reads o through K-1-k). The
weight's gradient loops over the pairs in both ways: gathering the empty slots there costs more
than the scatter saves.

Both ways' backwards recompute the gathers rather than keep them from the forward (they would cost
pairs x channels floats per layer). The timings behind these choices, and the variants tried and
not kept, are in docs/findings.md.
"""

from __future__ import annotations

import torch

from .kernel_map import KernelMap

# CPU matmuls with fewer output columns than this run about three times slower than with this
# many (MKL on AVX2): narrower weights get zero columns up to it and the result is sliced back.
MIN_CPU_COLUMNS = 16


def _widened(weight: torch.Tensor, on_cpu: bool) -> torch.Tensor:
    """[..., C_out] weight with zero columns appended up to MIN_CPU_COLUMNS on CPU."""
    missing = MIN_CPU_COLUMNS - weight.shape[-1]
    if not on_cpu or missing <= 0:
        return weight
    return torch.cat([weight, weight.new_zeros((*weight.shape[:-1], missing))], dim=-1)


def _narrowed(out: torch.Tensor, columns: int) -> torch.Tensor:
    """The first `columns` of a widened result, contiguous."""
    return out if out.shape[1] == columns else out[:, :columns].contiguous()


def _accumulate(features: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    """[n_out, C_out]: out[o] += features[i] @ weight[k] over every pair (i, o, k) of the map."""
    columns = weight.shape[2]
    weight = _widened(weight, features.is_cpu)
    out = features.new_zeros((kmap.n_out, weight.shape[2]))
    if kmap.identity_offset is not None:  # the centre offset pairs every row with itself
        out.addmm_(features, weight[kmap.identity_offset])
    for k, start, end in kmap.segments:
        rows = features.index_select(0, kmap.in_index[start:end])
        out.index_add_(0, kmap.out_index[start:end], rows @ weight[k])
    return _narrowed(out, columns)


def _weight_gradient(
    features: torch.Tensor, grad_out: torch.Tensor, weight: torch.Tensor, kmap: KernelMap
) -> torch.Tensor:
    """dL/dW[k] = sum over offset k's pairs (i, o) of features[i]^T grad_out[o]."""
    grad_weight = torch.zeros_like(weight)
    if kmap.identity_offset is not None:
        grad_weight[kmap.identity_offset].addmm_(features.t(), grad_out)
    for k, start, end in kmap.segments:
        rows = features.index_select(0, kmap.in_index[start:end])
        grad_weight[k].addmm_(rows.t(), grad_out.index_select(0, kmap.out_index[start:end]))
    return grad_weight


# Submanifold layers with at most this many input and output channels use the gather-GEMM, and
# every layer in these dtypes.
GATHER_MAX_CHANNELS = 32
GATHER_EVERY_MAP = (torch.bfloat16,)
# Gathered elements per block (rows x K x C_in): ~1.7 MB of float32 on CPU, which stays in cache;
# 256 MB on a GPU, whole layers of a batch, so that it does not wait on launches.
GATHER_BLOCK = 32768 * 27 // 2
GATHER_BLOCK_GPU = 1 << 26


def _gathered_matmul(source: torch.Tensor, weight: torch.Tensor, table: torch.Tensor) -> torch.Tensor:
    """[n_out, C_out] = concat over k of source[table[:, k]] (zeros where table = len(source)) @ weight,
    weight being [K * C_in, C_out]."""
    channels, columns = source.shape[1], weight.shape[1]
    weight = _widened(weight, source.is_cpu)
    padded = torch.cat([source, source.new_zeros(1, channels)])
    out = source.new_empty((table.shape[0], weight.shape[1]))
    rows = max(1, (GATHER_BLOCK if source.is_cpu else GATHER_BLOCK_GPU) // (table.shape[1] * channels))
    for start in range(0, table.shape[0], rows):
        block = padded.index_select(0, table[start : start + rows].reshape(-1)).view(-1, weight.shape[0])
        torch.mm(block, weight, out=out[start : start + rows])
    return _narrowed(out, columns)


def _gathered_input_gradient(grad_out: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    """dL/dfeatures by the gather-GEMM over the transposed map, each weight transposed."""
    if kmap.identity_offset is not None:  # a submanifold map: its own table, the offsets reversed
        table, weight_t = kmap.table, weight.flip(0).transpose(1, 2)
    else:
        table, weight_t = kmap.transposed.table, weight.transpose(1, 2)
    return _gathered_matmul(grad_out, weight_t.reshape(-1, weight.shape[1]), table)


class SparseConvFunction(torch.autograd.Function):
    @staticmethod
    def forward(ctx, features: torch.Tensor, weight: torch.Tensor, kmap: KernelMap, gather: bool) -> torch.Tensor:
        ctx.save_for_backward(features, weight)
        ctx.kmap, ctx.gather = kmap, gather
        if gather:
            return _gathered_matmul(features, weight.reshape(-1, weight.shape[2]), kmap.table)
        return _accumulate(features, weight, kmap)

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        features, weight = ctx.saved_tensors
        kmap: KernelMap = ctx.kmap
        grad_out = grad_out.contiguous()
        need_x, need_w = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        if ctx.gather or not need_x:  # the weight's gradient over the pairs either way
            grad_features = _gathered_input_gradient(grad_out, weight, kmap) if need_x else None
            return grad_features, _weight_gradient(features, grad_out, weight, kmap) if need_w else None, None, None
        weight_t = _widened(weight.transpose(1, 2), features.is_cpu)
        grad_features = features.new_zeros((features.shape[0], weight_t.shape[2]))
        grad_weight = torch.zeros_like(weight) if need_w else None
        k = kmap.identity_offset
        if k is not None:
            grad_features.addmm_(grad_out, weight_t[k])
            if need_w:
                grad_weight[k].addmm_(features.t(), grad_out)
        # One gather of grad_out per segment serves both gradients (faster than two loops).
        for k, start, end in kmap.segments:
            g = grad_out.index_select(0, kmap.out_index[start:end])
            grad_features.index_add_(0, kmap.in_index[start:end], g @ weight_t[k])
            if need_w:
                grad_weight[k].addmm_(features.index_select(0, kmap.in_index[start:end]).t(), g)
        return _narrowed(grad_features, features.shape[1]), grad_weight, None, None


def uses_gather(kmap: KernelMap, c_in: int, c_out: int, dtype: torch.dtype) -> bool:
    """Whether a layer runs the gather-GEMM (the module docstring says when it wins)."""
    if dtype in GATHER_EVERY_MAP:
        return True
    return kmap.identity_offset is not None and max(c_in, c_out) <= GATHER_MAX_CHANNELS


def sparse_conv(features: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    """[n_out, C_out] = sum over the map's pairs of features[in] @ weight[k]; weight is [K, C_in, C_out],
    used in the features' dtype."""
    weight = weight.to(features.dtype)
    gather = uses_gather(kmap, weight.shape[1], weight.shape[2], features.dtype)
    return SparseConvFunction.apply(features, weight, kmap, gather)
