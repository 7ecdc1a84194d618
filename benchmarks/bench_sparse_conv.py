"""Sparse convolution on a real KITTI sweep: forward and backward ms per layer type, and the
4-layer probe net of DESIGN.md against the probe's figures (230 ms fwd / 271 ms bwd).

    PYTHONPATH=src python benchmarks/bench_sparse_conv.py [--data ROOT] [--threads 2] [--device cpu]
"""

from __future__ import annotations

import argparse

import torch
from torch import nn

from common import (DEFAULT_SWEEPS, describe_machine, median_ms, memory_label, peak_memory_mb, print_table,
                    reset_peak_memory)
from selfvoxelo.config import PreprocessConfig
from selfvoxelo.datasets import open_dataset
from selfvoxelo.model.sparse import SparseConv3d, SparseInverseConv3d, SparseSequential, SparseTensor, SubMConv3d
from selfvoxelo.preprocess import voxelize_sweeps

PROBE_FORWARD_MS, PROBE_BACKWARD_MS = 230.0, 271.0


def sweep_tensor(root, device, channels: int) -> SparseTensor:
    # No voxel cap: the probe ran on all ~43k voxels of a sweep.
    cfg = PreprocessConfig(max_voxels=10**6)
    batch = voxelize_sweeps([open_dataset(root, "07")[0]], cfg, device)
    features = torch.randn(batch.coords.shape[0], channels, device=device)
    return SparseTensor(features, batch.coords, batch.grid.shape, 1)


def fresh(x: SparseTensor, requires_grad: bool) -> SparseTensor:
    """The same voxels with an empty map cache (so a run includes building the neighbour tables);
    the history stays (an inverse conv reuses its strided conv's pairs, it builds nothing)."""
    return SparseTensor(x.features.detach().requires_grad_(requires_grad), x.coords, x.spatial_shape, x.batch_size,
                        history=x.history)


def time_layer(make_input, layer: nn.Module, device, repeats: int) -> list:
    x0 = make_input()
    shared = fresh(x0, True)
    layer(shared)  # builds and caches the maps of `shared`
    forward_cold = median_ms(lambda: layer(fresh(x0, False)), repeats, device=device)
    with torch.no_grad():
        forward = median_ms(lambda: layer(shared), repeats, device=device)
    reset_peak_memory(device)
    out = layer(shared)
    grad = torch.randn_like(out.features)

    def backward():
        y = layer(shared)
        y.features.backward(grad)

    total = median_ms(backward, repeats, device=device)
    peak = peak_memory_mb(device)
    n = x0.features.shape[0]
    return [f"{forward_cold:.1f}", f"{forward:.1f}", f"{total - forward:.1f}", f"{n / forward * 1e3 / 1e6:.2f}", f"{peak:.0f}"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DEFAULT_SWEEPS))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    torch.manual_seed(0)

    x16 = sweep_tensor(args.data, device, 16)
    print(f"{describe_machine(device)}; sweep 07/000000: {x16.features.shape[0]} voxels (no cap)\n")

    down = SparseConv3d(32, 64, 3, stride=2, padding=1).to(device)
    x32 = sweep_tensor(args.data, device, 32)
    coarse = down(x32)
    rows = []
    rows.append(["SubMConv3d 16->32"] + time_layer(lambda: x16, SubMConv3d(16, 32).to(device), device, args.repeats))
    rows.append(["SparseConv3d 32->64 s2"] + time_layer(lambda: x32, down, device, args.repeats))

    def coarse_input():
        return SparseTensor(torch.randn(coarse.features.shape[0], 64, device=device), coarse.coords,
                            coarse.spatial_shape, 1, history=coarse.history)

    rows.append(["SparseInverseConv3d 64->32"] + time_layer(coarse_input, SparseInverseConv3d(64, 32).to(device),
                                                            device, args.repeats))
    print_table(["layer", "fwd ms (maps built)", "fwd ms (maps cached)", "bwd ms", "Mvoxel/s fwd", memory_label(device)], rows)

    # The probe of DESIGN.md: 4 submanifold layers 7->16->32->64->32 with BN and ReLU.
    widths = [7, 16, 32, 64, 32]
    layers = []
    for c_in, c_out in zip(widths[:-1], widths[1:]):
        layers += [SubMConv3d(c_in, c_out, bias=False), nn.BatchNorm1d(c_out), nn.ReLU()]
    net = SparseSequential(*layers).to(device)
    x7 = sweep_tensor(args.data, device, 7)
    forward = median_ms(lambda: net(fresh(x7, False)), args.repeats, device=device)
    reset_peak_memory(device)
    grad = torch.randn(x7.features.shape[0], 32, device=device)

    def step():
        net(fresh(x7, True)).features.backward(grad)

    backward = median_ms(step, args.repeats, device=device) - forward
    peak = peak_memory_mb(device)
    print(f"\n4-layer probe net (SubM 7-16-32-64-32, BN, ReLU; maps built each run) on {x7.features.shape[0]} voxels:")
    print_table(["", "fwd ms", "bwd ms", memory_label(device)], [
        ["selfvoxelo", f"{forward:.1f}", f"{backward:.1f}", f"{peak:.0f}"],
        ["DESIGN.md probe (same machine kind, 2 threads)", f"{PROBE_FORWARD_MS:.0f}", f"{PROBE_BACKWARD_MS:.0f}", "-"],
        ["ratio probe / selfvoxelo", f"{PROBE_FORWARD_MS / forward:.2f}x", f"{PROBE_BACKWARD_MS / backward:.2f}x", ""],
    ])


if __name__ == "__main__":
    main()
