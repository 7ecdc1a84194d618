"""Neighbour tables ("kernel maps") of sparse convolutions: which input feeds which output through
which kernel offset.

A map is held in one of two forms, and the other is derived when first asked for: the (input row,
output row) pairs of every offset, grouped by offset, which the gather-GEMM-scatter loops over; or
the [N, K] table, empty slots included, which the gather-GEMM reads. Cells are found with integer
keys of (batch, z, y, x) in a grid padded by the kernel radius, so a neighbour key is the cell key
plus a constant per offset and never wraps into another row. A submanifold map reads its table
from a dense index of one grid (each voxel's row written at its key), or, where the grid is too
large for that, searches sorted keys. A strided map finds its output cells from the inputs (each
input cell reaches the outputs whose receptive field holds it), so no search is needed at all; the
inverse convolution uses the same pairs with input and output swapped.
"""

from __future__ import annotations

import math
from functools import cached_property

import torch

Triple = tuple[int, int, int]

# Rows per matmul on CPU: gathered blocks this size stay in cache and are reused by the allocator;
# one large gather of every pair costs several times more there (page faults on fresh buffers). A
# GPU takes each offset's pairs whole: small blocks would leave it waiting on kernel launches.
CHUNK_ROWS = 8192


class KernelMap:
    """The pairs of one convolution, held as the (input row, output row) pairs grouped by offset,
    as the [n_out, K] table, or both: each is derived from the other when first asked for."""

    def __init__(
        self,
        n_in: int,
        n_out: int,
        identity_offset: int | None,  # offset whose pairs are (i, i) for all rows (submanifold centre)
        *,
        pairs: tuple[torch.Tensor, torch.Tensor, list[int]] | None = None,
        table: torch.Tensor | None = None,
    ):
        if (pairs is None) == (table is None):
            raise ValueError("a kernel map is built from its pairs or from its table")
        self.n_in, self.n_out, self.identity_offset = n_in, n_out, identity_offset
        if pairs is not None:
            self.__dict__["_pairs"] = pairs
        else:
            self.__dict__["table"] = table

    @cached_property
    def _pairs(self) -> tuple[torch.Tensor, torch.Tensor, list[int]]:
        by_offset = self.table.t()
        found = by_offset != self.n_in
        offset, out_index = torch.nonzero(found, as_tuple=True)  # grouped by offset
        return by_offset[offset, out_index].long(), out_index, found.sum(1).tolist()

    @property
    def in_index(self) -> torch.Tensor:
        """[P] int64 input rows, grouped by offset."""
        return self._pairs[0]

    @property
    def out_index(self) -> torch.Tensor:
        """[P] int64 output rows."""
        return self._pairs[1]

    @property
    def pair_counts(self) -> list[int]:
        """Pairs per kernel offset (K entries)."""
        return self._pairs[2]

    @cached_property
    def segments(self) -> list[tuple[int, int, int]]:
        """(offset, start, end) of at most CHUNK_ROWS pairs each on CPU, the identity offset left out."""
        segments = []
        rows = CHUNK_ROWS if self.in_index.is_cpu else max([1, *self.pair_counts])
        start = 0
        for k, count in enumerate(self.pair_counts):
            if k != self.identity_offset:
                for s in range(start, start + count, rows):
                    segments.append((k, s, min(s + rows, start + count)))
            start += count
        return segments

    @cached_property
    def table(self) -> torch.Tensor:
        """[n_out, K] int32: the input row read by each output through each offset, n_in where
        there is none (a row of zeros appended to the input serves those)."""
        counts = self.pair_counts
        table = self.in_index.new_full((self.n_out, len(counts)), self.n_in, dtype=torch.int32)
        offsets = torch.repeat_interleave(
            torch.arange(len(counts), device=self.in_index.device), torch.tensor(counts, device=self.in_index.device)
        )
        table[self.out_index, offsets] = self.in_index.int()
        return table

    @cached_property
    def transposed(self) -> KernelMap:
        """The same pairs read backwards: the map of the inverse (transposed) convolution."""
        pairs = (self.out_index, self.in_index, self.pair_counts)
        return KernelMap(self.n_out, self.n_in, self.identity_offset, pairs=pairs)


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


# A submanifold map looks its neighbours up in a dense [cells] index of one grid where the grid,
# padded by the kernel radius, has at most this many cells (64 MB of int32); larger grids (the
# paper's first level) search sorted keys instead.
DENSE_LOOKUP_CELLS = 1 << 24


def submanifold_map(coords: torch.Tensor, shape: Triple, kernel_size: Triple) -> KernelMap:
    """Pairs of a submanifold convolution: outputs are the inputs; offset d reads the input at
    out + d (d from -(k - 1) / 2 to (k - 1) / 2 per axis) when that cell is active."""
    if any(k % 2 == 0 for k in kernel_size):
        raise ValueError(f"submanifold kernels must be odd, got {kernel_size}")
    radius = tuple(k // 2 for k in kernel_size)
    if math.prod(s + 2 * r for s, r in zip(shape, radius)) <= DENSE_LOOKUP_CELLS:
        return _looked_up_map(coords, shape, kernel_size)
    return _searched_map(coords, shape, kernel_size)


def _looked_up_map(coords: torch.Tensor, shape: Triple, kernel_size: Triple) -> KernelMap:
    """The table read from a dense index of one grid at a time: each voxel's row number is written
    at its cell, the K neighbour cells are read, and the cells are cleared for the next grid. No
    sort, and a table with no pairs to scatter."""
    radius = tuple(k // 2 for k in kernel_size)
    D, H, W = (s + 2 * r for s, r in zip(shape, radius))
    n = coords.shape[0]
    c = coords.int()
    local = ((c[:, 1] + radius[0]) * H + c[:, 2] + radius[1]) * W + c[:, 3] + radius[2]
    steps = [
        (dz * H + dy) * W + dx
        for dz in range(-radius[0], radius[0] + 1)
        for dy in range(-radius[1], radius[1] + 1)
        for dx in range(-radius[2], radius[2] + 1)
    ]
    steps = torch.tensor(steps, dtype=torch.int32, device=coords.device)
    index = torch.full((D * H * W,), n, dtype=torch.int32, device=coords.device)

    def look_up(cells: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        index[cells] = rows
        found = index[cells.unsqueeze(1) + steps]
        index[cells] = n
        return found

    grids = _rows_by_batch(c[:, 0])
    if grids is None:
        table = look_up(local, torch.arange(n, dtype=torch.int32, device=coords.device))
    else:
        table = torch.empty((n, len(steps)), dtype=torch.int32, device=coords.device)
        for rows in grids:
            table[rows] = look_up(local[rows], rows.int())
    return KernelMap(n, n, (len(steps) - 1) // 2, table=table)


def _rows_by_batch(batch: torch.Tensor) -> list[torch.Tensor] | None:
    """The rows of each grid of a batch; None for a batch of one grid."""
    if batch.shape[0] == 0 or bool((batch == batch[0]).all()):
        return None
    return [torch.nonzero(batch == b).squeeze(1) for b in torch.unique(batch).tolist()]


def _searched_map(coords: torch.Tensor, shape: Triple, kernel_size: Triple) -> KernelMap:
    """The pairs found in sorted keys, for grids too large to index densely.

    Cells along x are neighbours in key order, so one searchsorted per (dz, dy) row finds the row's
    first candidate and its kx cells are read off consecutive positions. Pairs are symmetric (o
    reads i through d exactly when i reads o through -d), so only rows with (dz, dy) >= (0, 0) are
    searched and the others are their mirror images.
    """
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
    counts = [pairs[k][0].shape[0] for k in range(volume)]
    return KernelMap(n, n, (volume - 1) // 2, pairs=(in_index, out_index, counts))


def strided_output_shape(shape: Triple, kernel_size: Triple, stride: Triple, padding: Triple) -> Triple:
    return tuple((s + 2 * p - k) // st + 1 for s, k, st, p in zip(shape, kernel_size, stride, padding))


def strided_map(
    coords: torch.Tensor, shape: Triple, kernel_size: Triple, stride: Triple, padding: Triple
) -> tuple[KernelMap, torch.Tensor, Triple]:
    """Pairs, output coords [M, 4] int32 (sorted) and output shape of a strided convolution.

    Output q reads input p = q * stride - padding + k through offset k; q is active when any of its
    inputs is. Each input and offset give one candidate q = (p + padding - k) / stride, kept when it
    divides evenly and lies inside the output grid; this is decided per axis ([k_axis, N] each) and
    combined by broadcasting into [K, N] keys, so the candidates are never built as coordinates.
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
    terms[2] = terms[2] + c[:, 0].unsqueeze(0) * (D * H * W)  # the batch's grid
    kz, ky, kx = kernel_size
    ok = (valid[0].view(kz, 1, 1, -1) & valid[1].view(1, ky, 1, -1) & valid[2].view(1, 1, kx, -1)).view(
        kz * ky * kx, -1
    )
    keys = terms[0].view(kz, 1, 1, -1) + terms[1].view(1, ky, 1, -1) + terms[2].view(1, 1, kx, -1)
    in_index = torch.nonzero(ok)[:, 1]  # grouped by offset
    key = keys.view(kz * ky * kx, -1)[ok]
    out_keys, out_index = torch.unique(key, sorted=True, return_inverse=True)
    out_coords = torch.stack(
        [out_keys // (D * H * W), (out_keys // (H * W)) % D, (out_keys // W) % H, out_keys % W], 1
    ).int()
    kmap = KernelMap(coords.shape[0], out_coords.shape[0], None, pairs=(in_index, out_index, ok.sum(1).tolist()))
    return kmap, out_coords, out_shape
