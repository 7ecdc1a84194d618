"""Neighbour tables ("kernel maps") of sparse convolutions: which input feeds which output through
which kernel offset.

A map holds the (input row, output row) pairs of every kernel offset, grouped by offset, as two
int64 vectors (the [N, K] neighbour table with its empty slots left out), plus the segment
boundaries the convolution loops over; the full table, empty slots included, is built when a
convolution gathers by it. Cells are found with integer keys of (batch, z, y, x)
(int32 where the batch's grids fit, else int64) in a grid padded by the kernel radius, so a
neighbour key is the cell key plus a constant per offset and never wraps into another row;
sorted keys (one sort, skipped when the voxels come sorted) and searchsorted build a submanifold
map. A strided map finds its output cells from the inputs (each input cell reaches the outputs
whose receptive field holds it), so no search is needed at all; the inverse convolution uses the
same pairs with input and output swapped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import torch

Triple = tuple[int, int, int]

# Rows per matmul on CPU: gathered blocks this size stay in cache and are reused by the allocator;
# one large gather of every pair costs several times more there (page faults on fresh buffers). A
# GPU takes each offset's pairs whole: small blocks would leave it waiting on kernel launches.
CHUNK_ROWS = 8192


@dataclass
class KernelMap:
    in_index: torch.Tensor  # [P] int64 input rows
    out_index: torch.Tensor  # [P] int64 output rows
    pair_counts: list[int]  # pairs per kernel offset (K entries); pairs are grouped by offset
    n_in: int
    n_out: int
    identity_offset: int | None  # offset whose pairs are (i, i) for all rows (submanifold centre)
    # (offset, start, end) of at most CHUNK_ROWS pairs each on CPU, the identity offset left out
    segments: list[tuple[int, int, int]] = field(init=False)

    def __post_init__(self):
        self.segments = []
        rows = CHUNK_ROWS if self.in_index.is_cpu else max([1, *self.pair_counts])
        start = 0
        for k, count in enumerate(self.pair_counts):
            if k != self.identity_offset:
                for s in range(start, start + count, rows):
                    self.segments.append((k, s, min(s + rows, start + count)))
            start += count

    @cached_property
    def table(self) -> torch.Tensor:
        """[n_out, K] int64: the input row read by each output through each offset, n_in where
        there is none (a row of zeros appended to the input serves those)."""
        table = self.in_index.new_full((self.n_out, len(self.pair_counts)), self.n_in)
        counts = torch.tensor(self.pair_counts, device=self.in_index.device)
        offsets = torch.repeat_interleave(torch.arange(len(self.pair_counts), device=self.in_index.device), counts)
        table[self.out_index, offsets] = self.in_index
        return table

    @cached_property
    def transposed(self) -> KernelMap:
        """The same pairs read backwards: the map of the inverse (transposed) convolution."""
        return KernelMap(self.out_index, self.in_index, self.pair_counts, self.n_out, self.n_in, self.identity_offset)


def key_dtype(coords: torch.Tensor, cells: int) -> torch.dtype:
    """int32 when every key of the batch's grids of `cells` cells each fits, else int64: int32 keys
    sort about twice as fast on CPU (the strided maps' unique; searchsorted is no faster). The paper
    grid padded for a 3^3 kernel holds 45.6M cells, so int32 serves batches of up to 47 sweeps."""
    batches = int(coords[:, 0].max()) + 1 if coords.shape[0] else 1
    return torch.int32 if batches * cells < 2**31 else torch.int64


def cell_keys(coords: torch.Tensor, shape: Triple, pad: Triple) -> torch.Tensor:
    """Keys of [N, 4] (batch, z, y, x) coords in a grid of `shape` padded by `pad` on each side."""
    D, H, W = (s + 2 * p for s, p in zip(shape, pad))
    c = coords.to(key_dtype(coords, D * H * W))
    return ((c[:, 0] * D + c[:, 1] + pad[0]) * H + c[:, 2] + pad[1]) * W + c[:, 3] + pad[2]


def _sorted(keys: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Keys in ascending order and the permutation that sorts them (None when already sorted, as
    voxelisation and strided maps leave them)."""
    if keys.shape[0] < 2 or bool((keys[1:] > keys[:-1]).all()):
        return keys, None
    sorted_keys, order = torch.sort(keys)
    return sorted_keys, order


def submanifold_map(coords: torch.Tensor, shape: Triple, kernel_size: Triple) -> KernelMap:
    """Pairs of a submanifold convolution: outputs are the inputs; offset d reads the input at
    out + d (d from -(k - 1) / 2 to (k - 1) / 2 per axis) when that cell is active.

    Cells along x are neighbours in key order, so one searchsorted per (dz, dy) row finds the row's
    first candidate and its kx cells are read off consecutive positions. Pairs are symmetric (o
    reads i through d exactly when i reads o through -d), so only rows with (dz, dy) >= (0, 0) are
    searched and the others are their mirror images.
    """
    if any(k % 2 == 0 for k in kernel_size):
        raise ValueError(f"submanifold kernels must be odd, got {kernel_size}")
    radius = tuple(k // 2 for k in kernel_size)
    n = coords.shape[0]
    keys, order = _sorted(cell_keys(coords, shape, radius))
    _, H, W = (s + 2 * p for s, p in zip(shape, radius))
    padded = torch.cat([keys, keys.new_full((kernel_size[2] + 1,), -1)])  # reads past the end find nothing
    kx_size = kernel_size[2]
    searched, found_rows, index_rows = [], [], []
    for dz in range(0, radius[0] + 1):
        for dy in range(-radius[1] if dz else 0, radius[1] + 1):
            first = keys + (dz * H + dy) * W - radius[2]
            position = torch.searchsorted(keys, first)
            for dx in range(kx_size):
                hit = padded[position] == first + dx
                searched.append(((dz + radius[0]) * kernel_size[1] + dy + radius[1]) * kx_size + dx)
                found_rows.append(hit)
                index_rows.append(position)
                position = position + hit  # the next cell of the row, if this one was present
    found = torch.stack(found_rows)
    row, col = torch.nonzero(found, as_tuple=True)
    hits = torch.stack(index_rows)[row, col]
    counts = found.sum(1).tolist()
    pairs: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    for k, hit_in, at in zip(searched, hits.split(counts), col.split(counts)):
        pairs[k] = (hit_in, at)  # (in, out)
        pairs.setdefault(math.prod(kernel_size) - 1 - k, (at, hit_in))  # mirrored offset: swapped
    volume = math.prod(kernel_size)
    in_index = torch.cat([pairs[k][0] for k in range(volume)])
    out_index = torch.cat([pairs[k][1] for k in range(volume)])
    if order is not None:  # positions are in sorted order: map both ends back to input rows
        in_index, out_index = order[in_index], order[out_index]
    return KernelMap(in_index, out_index, [pairs[k][0].shape[0] for k in range(volume)], n, n, (volume - 1) // 2)


def strided_output_shape(shape: Triple, kernel_size: Triple, stride: Triple, padding: Triple) -> Triple:
    return tuple((s + 2 * p - k) // st + 1 for s, k, st, p in zip(shape, kernel_size, stride, padding))


def strided_map(
    coords: torch.Tensor, shape: Triple, kernel_size: Triple, stride: Triple, padding: Triple
) -> tuple[KernelMap, torch.Tensor, Triple]:
    """Pairs, output coords [M, 4] int32 (sorted) and output shape of a strided convolution.

    Output q reads input p = q * stride - padding + k through offset k; q is active when any of its
    inputs is. Each input and offset give one candidate q = (p + padding - k) / stride, kept when it
    divides evenly and lies inside the output grid; this is decided per axis ([k_axis, N] each) and
    combined by broadcasting, so the [K, N] candidates are never built as coordinates.
    """
    device = coords.device
    out_shape = strided_output_shape(shape, kernel_size, stride, padding)
    D, H, W = out_shape
    c = coords.to(key_dtype(coords, D * H * W))
    place = (H * W, W, 1)  # key weight of each axis
    terms, valid = [], []
    for axis in range(3):
        k = torch.arange(kernel_size[axis], device=device, dtype=c.dtype).unsqueeze(1)  # [k, 1]
        numerator = c[:, axis + 1].unsqueeze(0) + padding[axis] - k  # [k, N]
        q = torch.div(numerator, stride[axis], rounding_mode="floor")
        valid.append((q * stride[axis] == numerator) & (q >= 0) & (q < out_shape[axis]))
        terms.append(q * place[axis])
    kz, ky, kx = kernel_size
    ok = valid[0].view(kz, 1, 1, -1) & valid[1].view(1, ky, 1, -1) & valid[2].view(1, 1, kx, -1)
    flat_k, in_index = torch.nonzero(ok.view(kz * ky * kx, -1), as_tuple=True)  # grouped by offset
    iz, iy, ix = flat_k // (ky * kx), (flat_k // kx) % ky, flat_k % kx
    key = c[in_index, 0] * (D * H * W) + terms[0][iz, in_index] + terms[1][iy, in_index] + terms[2][ix, in_index]
    out_keys, out_index = torch.unique(key, sorted=True, return_inverse=True)
    out_coords = torch.stack(
        [out_keys // (D * H * W), (out_keys // (H * W)) % D, (out_keys // W) % H, out_keys % W], 1
    ).int()
    counts = ok.view(kz * ky * kx, -1).sum(1).tolist()
    return KernelMap(in_index, out_index, counts, coords.shape[0], out_coords.shape[0], None), out_coords, out_shape
