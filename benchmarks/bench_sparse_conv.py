"""Sparse convolution on a real KITTI sweep: forward and backward ms per layer type, the 4-layer
probe net of the design notes (docs/findings.md) against its figures (230 ms fwd / 271 ms bwd), and
the shipped net's narrow layers and encoder with their CPU matmuls widened to 16 columns against
the same not widened, call by call in turn.

    python benchmarks/bench_sparse_conv.py [--threads 2] [--device cpu]
"""

from __future__ import annotations

import contextlib
import statistics
import time

import torch
from harness import PeakMemory, kitti_sweeps, machine_line, median_ms, parse_args, print_table
from torch import nn

from selfvoxelo.config import PreprocessConfig
from selfvoxelo.datasets import open_dataset
from selfvoxelo.model.sparse import (
    SparseConv3d,
    SparseInverseConv3d,
    SparseSequential,
    SparseTensor,
    SubMConv3d,
    functional,
)
from selfvoxelo.preprocess import voxelize_sweeps

PROBE_FORWARD_MS, PROBE_BACKWARD_MS = 230.0, 271.0
PAIRS = 40  # calls of each case widened and not, in turn


def sweep_tensor(root, device, channels: int) -> SparseTensor:
    # No voxel cap: the probe ran on all ~43k voxels of a sweep.
    batch = voxelize_sweeps([open_dataset(root, "07")[0]], PreprocessConfig(max_voxels=10**6), device)
    features = torch.randn(batch.coords.shape[0], channels, device=device)
    return SparseTensor(features, batch.coords, batch.grid.shape, 1)


def fresh(x: SparseTensor, requires_grad: bool) -> SparseTensor:
    """The same voxels with an empty map cache (so a run includes building the neighbour tables);
    the history stays (an inverse conv reuses its strided conv's pairs, it builds nothing)."""
    return SparseTensor(
        x.features.detach().requires_grad_(requires_grad), x.coords, x.spatial_shape, x.batch_size, history=x.history
    )


def forward_backward_ms(forward, grad: torch.Tensor, repeats: int, sync) -> tuple[float, float]:
    """Median ms of the forward and of the backward, each timed on its own in every run (a
    difference of two medians goes wrong on a busy machine)."""
    sync = sync or (lambda: None)
    forward().features.backward(grad)  # warm-up
    times = []
    for _ in range(repeats):
        sync()
        start = time.perf_counter()
        out = forward()
        sync()
        middle = time.perf_counter()
        out.features.backward(grad)
        sync()
        times.append(((middle - start) * 1e3, (time.perf_counter() - middle) * 1e3))
    return statistics.median(t[0] for t in times), statistics.median(t[1] for t in times)


def time_layer(x0: SparseTensor, layer: nn.Module, repeats: int, sync, cuda: bool) -> list:
    shared = fresh(x0, True)
    layer(shared)  # builds and caches the maps of `shared`
    cold, _ = median_ms(lambda: layer(fresh(x0, False)), repeats, sync=sync)
    grad = torch.randn_like(layer(shared).features)
    with PeakMemory(cuda) as memory:
        forward, backward = forward_backward_ms(lambda: layer(shared), grad, repeats, sync)
    peak = memory.cuda_peak_mb if cuda else memory.peak_mb
    return [cold, forward, backward, x0.features.shape[0] / forward / 1e3, peak]


def main() -> None:
    args = parse_args(__doc__, repeats=5)
    root = kitti_sweeps()
    device = torch.device(args.device)
    cuda = device.type == "cuda"
    sync = torch.cuda.synchronize if cuda else None
    torch.manual_seed(0)

    x16, x32 = sweep_tensor(root, device, 16), sweep_tensor(root, device, 32)
    down = SparseConv3d(32, 64, 3, stride=2, padding=1).to(device)
    coarse = down(x32)
    x64 = SparseTensor(
        torch.randn(coarse.features.shape[0], 64, device=device),
        coarse.coords,
        coarse.spatial_shape,
        1,
        history=coarse.history,
    )
    rows = [
        ["SubMConv3d 16->32"] + time_layer(x16, SubMConv3d(16, 32).to(device), args.repeats, sync, cuda),
        ["SparseConv3d 32->64 s2"] + time_layer(x32, down, args.repeats, sync, cuda),
        ["SparseInverseConv3d 64->32"]
        + time_layer(x64, SparseInverseConv3d(64, 32).to(device), args.repeats, sync, cuda),
    ]
    memory_column = "peak CUDA MB" if cuda else "peak MB (RSS added)"
    print_table(
        f"Sparse conv layers, KITTI 07/000000, {x16.features.shape[0]} voxels (no cap); {machine_line()}, {device}",
        ["layer", "fwd ms (maps built)", "fwd ms (maps cached)", "bwd ms", "Mvoxel/s fwd", memory_column],
        rows,
    )

    # The design notes' probe: 4 submanifold layers 7->16->32->64->32 with BN and ReLU, maps built each run.
    widths = [7, 16, 32, 64, 32]
    layers = []
    for c_in, c_out in zip(widths[:-1], widths[1:]):
        layers += [SubMConv3d(c_in, c_out, bias=False), nn.BatchNorm1d(c_out), nn.ReLU()]
    net = SparseSequential(*layers).to(device)
    x7 = sweep_tensor(root, device, 7)
    grad = torch.randn(x7.features.shape[0], 32, device=device)
    with PeakMemory(cuda) as memory:
        forward, backward = forward_backward_ms(lambda: net(fresh(x7, True)), grad, args.repeats, sync)
    print_table(
        f"4-layer probe net (SubM 7-16-32-64-32, BN, ReLU) on {x7.features.shape[0]} voxels; {device}",
        ["implementation", "fwd ms", "bwd ms", memory_column],
        [
            ["selfvoxelo", forward, backward, memory.cuda_peak_mb if cuda else memory.peak_mb],
            ["DESIGN.md probe (2 CPU threads)", PROBE_FORWARD_MS, PROBE_BACKWARD_MS, "-"],
            ["probe / selfvoxelo", f"{PROBE_FORWARD_MS / forward:.2f}x", f"{PROBE_BACKWARD_MS / backward:.2f}x", ""],
        ],
    )
    rows, voxels = narrow_layer_rows(root, device, sync)
    print_table(
        f"the shipped net's narrow layers on 07/000000 ({voxels} voxels, maps built each run), medians of "
        f"{PAIRS} calls taken in turn; before: matmuls not widened",
        ["case", "ms", "ms before", "before / now, paired"],
        rows,
    )


class Undone:
    """Within it, CPU matmuls are not widened."""

    def __enter__(self):
        self.columns, functional.MIN_CPU_COLUMNS = functional.MIN_CPU_COLUMNS, 0

    def __exit__(self, *exc):
        functional.MIN_CPU_COLUMNS = self.columns


def narrow_layer_rows(root, device, sync) -> tuple[list[list], int]:
    """ms of the shipped net's narrow layers (maps built each run) and of its encoder on one sweep,
    widened and not, taken in turn call by call (PAIRS of each): this machine's speed drifts by
    more than the difference between one minute and the next."""
    from selfvoxelo.inference import MotionPredictor
    from selfvoxelo.model.checkpoint import load_model
    from selfvoxelo.zoo import shipped_model

    net = load_model(shipped_model(), device=device).eval()
    predictor = MotionPredictor(net).with_settings(mirror_average=False)
    sweep = open_dataset(root, "07")[0]
    voxels = predictor.voxels(sweep)
    x10 = SparseTensor(torch.randn(voxels.coords.shape[0], 10, device=device), voxels.coords, voxels.grid.shape, 1)
    first, down = SubMConv3d(10, 8, bias=False).to(device), SparseConv3d(8, 16, 3, 2, 1, bias=False).to(device)
    x8 = first(x10)
    grad = torch.randn_like(down(x8).features)
    cases = [  # (label, run, whether it takes gradients)
        ("SubMConv3d 10->8, fwd", lambda: first(fresh(x10, False)), False),
        ("SparseConv3d 8->16 s2, fwd + bwd", lambda: down(fresh(x8, True)).features.backward(grad), True),
        ("the shipped encoder, one sweep", lambda: predictor.encode_voxels(sweep, voxels), False),
    ]
    rows = []
    for label, run, gradients in cases:
        now, before = [], []
        with torch.set_grad_enabled(gradients):
            for i in range(PAIRS):  # which goes first alternates
                for undone in (False, True) if i % 2 == 0 else (True, False):
                    with Undone() if undone else contextlib.nullcontext():
                        (before if undone else now).append(median_ms(run, 1, warmup=0, sync=sync)[0])
        ratios = [b / a for a, b in zip(now, before)]
        rows.append([label, statistics.median(now), statistics.median(before), f"{statistics.median(ratios):.2f}x"])
    return rows, voxels.coords.shape[0]


if __name__ == "__main__":
    main()
