"""The network's runtime table (as the paper's Table 5) on real KITTI sweeps, for each config:
voxelisation, voxel feature extraction, odometry regression, total per frame, and one training
step (forward + backward of a pair). Targets, paper config, 2 CPU cores: inference <= 250 ms per
pair (a new frame against the cached previous one), training step <= 1.5 s.

The training step's loss is a STAND-IN until the real losses exist: squared translation +
(1 - q_w) + mean confidences + mean squared flows, so every output takes part in the backward.

    PYTHONPATH=src python benchmarks/bench_model.py [--data ROOT] [--threads 2] [--device cpu] [--configs paper small]
"""

from __future__ import annotations

import argparse
import multiprocessing

import torch

from common import (DEFAULT_SWEEPS, describe_machine, median_ms, memory_label, peak_memory_mb, print_table,
                    reset_peak_memory)
from selfvoxelo.config import load_config
from selfvoxelo.datasets import open_dataset
from selfvoxelo.model import build_model
from selfvoxelo.preprocess import voxelize_sweeps

# The paper's Table 5 (Xeon E5-2697A v4 + Tesla V100), ms.
PAPER_MS = {"voxelisation": 0.7, "voxel feature extraction": 65.8, "odometry regression": 21.9, "total per frame": 88.4}


def stand_in_loss(out) -> torch.Tensor:
    return (out.translation.square().sum() + (1 - out.quaternion[:, 0]).sum() + out.confidence_prev.mean()
            + out.confidence_curr.mean() + sum(f.flow.square().mean() for f in out.flows))


def measure(name: str, data: str, threads: int, device: str, repeats: int) -> list[list]:
    """One config's rows, in its own process so that its peak memory is its own."""
    torch.set_num_threads(threads)
    seq = open_dataset(data, "07")
    sweeps = (seq[0], seq[1])
    config = load_config(name)
    torch.manual_seed(0)
    net = build_model(config, device)
    prev_raw, curr_raw = sweeps
    prev = voxelize_sweeps([prev_raw], config.preprocess, device)
    curr = voxelize_sweeps([curr_raw], config.preprocess, device)

    net.eval()
    reset_peak_memory(device)
    with torch.no_grad():
        voxelise = median_ms(lambda: voxelize_sweeps([curr_raw], config.preprocess, device), repeats, device=device)
        encode = median_ms(lambda: net.encode(curr), repeats, device=device)
        bev_prev, bev_curr = net.encode(prev).bev, net.encode(curr).bev
        regress = median_ms(lambda: net.regress(bev_prev, bev_curr), repeats, device=device)
        frame = median_ms(lambda: net.regress(bev_prev, net.encode_points(curr_raw)), repeats, device=device)
        pair = median_ms(lambda: net.predict_motion(prev_raw, curr_raw), repeats, device=device)
        inference_peak = peak_memory_mb(device)

    net.train()
    reset_peak_memory(device)

    def step():
        net.zero_grad(set_to_none=True)
        stand_in_loss(net(prev, curr)).backward()

    train = median_ms(step, max(3, repeats // 2), device=device)
    train_peak = peak_memory_mb(device)
    voxels = f"{prev.features.shape[0]}+{curr.features.shape[0]}"

    def row(label, ms, paper_key=None, peak=""):
        paper = PAPER_MS.get(paper_key) if paper_key else None
        return [name, label, f"{ms:.1f}", f"{paper:.1f}" if paper else "", peak, voxels]

    return [
        row("voxelisation (normals + voxel means)", voxelise, "voxelisation"),
        row("voxel feature extraction (encoder, 1 sweep)", encode, "voxel feature extraction"),
        row("odometry regression", regress, "odometry regression"),
        row("total per frame (previous BEV cached)", frame, "total per frame", f"{inference_peak:.0f}"),
        row("pair from raw sweeps (both encoded)", pair),
        row("training step (fwd + bwd of a pair, stand-in loss)", train, None, f"{train_peak:.0f}"),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DEFAULT_SWEEPS))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--configs", nargs="+", default=["paper", "small"])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    seq = open_dataset(args.data, "07")
    print(f"{describe_machine(device)}; KITTI 07 sweeps 0 -> 1 ({len(seq[0])}, {len(seq[1])} points)\n")
    rows = []
    spawn = multiprocessing.get_context("spawn")
    for name in args.configs:
        with spawn.Pool(1) as pool:
            rows += pool.apply(measure, (name, args.data, args.threads, args.device, args.repeats))
    print_table(["config", "module", "ms", "paper ms (V100)", memory_label(device), "voxels prev+curr"], rows)
    print("\ntargets (paper config, 2 CPU cores): total per frame <= 250 ms, training step <= 1500 ms")


if __name__ == "__main__":
    main()
