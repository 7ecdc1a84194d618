"""Neighbour tables ("kernel maps") of sparse convolutions: which input feeds which output through
which kernel offset.

A map holds the (input row, output row) pairs of every kernel offset, grouped by offset, as two
int64 vectors, plus the segment boundaries the convolution loops over. Cells are found with int64
keys of (batch, z, y, x) in a grid padded by the kernel radius, so a neighbour key is the cell key
plus a constant per offset and never wraps into another row; one sort and one searchsorted over all
offsets build a submanifold map. A strided map finds its output cells from the inputs (each input
cell reaches the outputs whose receptive field holds it), so no search is needed at all; the inverse
convolution uses the same pairs with input and output swapped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from itertools import product

import torch

Triple = tuple[int, int, int]

# Rows per matmul: gathered blocks this size stay in cache and are reused by the allocator; one
# large gather of every pair costs several times more on CPU (page faults on fresh buffers).
CHUNK_ROWS = 8192


def kernel_offsets(kernel_size: Triple, device: torch.device) -> torch.Tensor:
    """[K, 3] offsets (dz, dy, dx) in 0..k-1, in the order of a dense conv3d weight's last three axes."""
    ranges = [range(k) for k in kernel_size]
    return torch.tensor(list(product(*ranges)), dtype=torch.long, device=device)


@dataclass
class KernelMap:
    in_index: torch.Tensor        # [P] int64 input rows
    out_index: torch.Tensor       # [P] int64 output rows
    pair_counts: list[int]        # pairs per kernel offset (K entries); pairs are grouped by offset
    n_in: int
    n_out: int
    identity_offset: int | None   # offset whose pairs are (i, i) for all rows (submanifold centre)
    # (offset, start, end) of at most CHUNK_ROWS pairs each, the identity offset left out
    segments: list[tuple[int, int, int]] = field(init=False)

    def __post_init__(self):
        self.segments = []
        start = 0
        for k, count in enumerate(self.pair_counts):
            if k != self.identity_offset:
                for s in range(start, start + count, CHUNK_ROWS):
                    self.segments.append((k, s, min(s + CHUNK_ROWS, start + count)))
            start += count

    @cached_property
    def transposed(self) -> "KernelMap":
        """The same pairs read backwards: the map of the inverse (transposed) convolution."""
        return KernelMap(self.out_index, self.in_index, self.pair_counts, self.n_out, self.n_in, self.identity_offset)


def cell_keys(coords: torch.Tensor, shape: Triple, pad: Triple) -> torch.Tensor:
    """int64 keys of [N, 4] (batch, z, y, x) coords in a grid of `shape` padded by `pad` on each side."""
    c = coords.long()
    D, H, W = (s + 2 * p for s, p in zip(shape, pad))
    return ((c[:, 0] * D + c[:, 1] + pad[0]) * H + c[:, 2] + pad[1]) * W + c[:, 3] + pad[2]


def submanifold_map(coords: torch.Tensor, shape: Triple, kernel_size: Triple) -> KernelMap:
    """Pairs of a submanifold convolution: outputs are the inputs; offset k reads the input at
    out + k - (kernel_size - 1) / 2 when that cell is active."""
    if any(k % 2 == 0 for k in kernel_size):
        raise ValueError(f"submanifold kernels must be odd, got {kernel_size}")
    radius = tuple(k // 2 for k in kernel_size)
    device = coords.device
    keys = cell_keys(coords, shape, radius)
    sorted_keys, order = torch.sort(keys)
    offsets = kernel_offsets(kernel_size, device) - torch.tensor(radius, device=device)
    _, H, W = (s + 2 * p for s, p in zip(shape, radius))
    deltas = (offsets[:, 0] * H + offsets[:, 1]) * W + offsets[:, 2]             # [K]
    wanted = keys.unsqueeze(0) + deltas.unsqueeze(1)                              # [K, N]
    position = torch.searchsorted(sorted_keys, wanted).clamp_max_(keys.shape[0] - 1)
    found = sorted_keys[position] == wanted
    k_index, out_index = torch.nonzero(found, as_tuple=True)                     # grouped by offset
    in_index = order[position[k_index, out_index]]
    counts = found.sum(1).tolist()
    centre = (offsets == 0).all(1).nonzero().item()
    n = coords.shape[0]
    return KernelMap(in_index, out_index, counts, n, n, centre)


def strided_output_shape(shape: Triple, kernel_size: Triple, stride: Triple, padding: Triple) -> Triple:
    return tuple((s + 2 * p - k) // st + 1 for s, k, st, p in zip(shape, kernel_size, stride, padding))


def strided_map(coords: torch.Tensor, shape: Triple, kernel_size: Triple, stride: Triple,
                padding: Triple) -> tuple[KernelMap, torch.Tensor, Triple]:
    """Pairs, output coords [M, 4] int32 (sorted) and output shape of a strided convolution.

    Output q reads input p = q * stride - padding + k through offset k; q is active when any of its
    inputs is. Each input and offset give one candidate q = (p + padding - k) / stride, kept when it
    divides evenly and lies inside the output grid.
    """
    device = coords.device
    out_shape = strided_output_shape(shape, kernel_size, stride, padding)
    c = coords.long()
    offsets = kernel_offsets(kernel_size, device)                                 # [K, 3]
    numerator = c[:, 1:].unsqueeze(0) + torch.tensor(padding, device=device) - offsets.unsqueeze(1)  # [K, N, 3]
    stride_t = torch.tensor(stride, device=device)
    q = torch.div(numerator, stride_t, rounding_mode="floor")
    valid = ((numerator - q * stride_t) == 0).all(-1) & (q >= 0).all(-1) & (q < torch.tensor(out_shape, device=device)).all(-1)
    k_index, in_index = torch.nonzero(valid, as_tuple=True)                      # grouped by offset
    out_cells = torch.cat([c[in_index, :1], q[k_index, in_index]], dim=1)         # [P, 4]
    out_keys, out_index = torch.unique(cell_keys(out_cells, out_shape, (0, 0, 0)), sorted=True, return_inverse=True)
    D, H, W = out_shape
    out_coords = torch.stack([out_keys // (D * H * W), (out_keys // (H * W)) % D, (out_keys // W) % H, out_keys % W], 1).int()
    counts = valid.sum(1).tolist()
    return KernelMap(in_index, out_index, counts, coords.shape[0], out_coords.shape[0], None), out_coords, out_shape
