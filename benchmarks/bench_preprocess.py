"""Preprocessing of a real 120k-point KITTI sweep: range image, normals, voxel means (target:
normals + voxelisation <= 20 ms on 2 CPU cores), against NumPy/scipy peers; and the mirror image
of the voxels that `model.mirror_average` encodes, against preprocessing the mirrored points again.

    python benchmarks/bench_preprocess.py [--threads 2] [--device cpu]
"""

from __future__ import annotations

import numpy as np
import torch
from harness import PeakMemory, kitti_sweeps, machine_line, median_ms, parse_args, print_table
from scipy.spatial import cKDTree

from selfvoxelo.config import PreprocessConfig
from selfvoxelo.datasets import open_dataset
from selfvoxelo.geometry import mirror_y
from selfvoxelo.preprocess import VoxelBatch, grid_of, point_normals, preprocess_sweep, project, voxelize


def pca_normals(xyz: np.ndarray, k: int = 16) -> np.ndarray:
    """Peer: PCA normals of k nearest neighbours (scipy cKDTree, all cores), as Open3D-style tools do."""
    _, index = cKDTree(xyz).query(xyz, k=k, workers=-1)
    neighbours = xyz[index] - xyz[index].mean(1, keepdims=True)
    return np.linalg.eigh(np.einsum("nki,nkj->nij", neighbours, neighbours))[1][:, :, 0]


def numpy_voxel_means(points: np.ndarray, normals: np.ndarray, cfg: PreprocessConfig) -> np.ndarray:
    """Peer: voxel means with np.unique and np.add.at."""
    cell = np.floor((points[:, :3] - np.float32(cfg.extent_min)) / np.float32(cfg.voxel_size)).astype(np.int64)
    nz, ny, nx = cfg.grid_shape
    inside = np.all((cell >= 0) & (cell < [nx, ny, nz]), axis=1)
    key = (cell[inside, 2] * ny + cell[inside, 1]) * nx + cell[inside, 0]
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 7), np.float32)
    np.add.at(sums, inverse, np.concatenate([points[inside, :3], normals[inside], points[inside, 3:]], 1))
    return sums / counts[:, None]


def main() -> None:
    args = parse_args(__doc__, repeats=15)
    root = kitti_sweeps()
    device = torch.device(args.device)
    cuda = device.type == "cuda"
    sync = torch.cuda.synchronize if cuda else None
    cfg = PreprocessConfig()
    raw = open_dataset(root, "07")[0]
    points = torch.from_numpy(raw.copy()).to(device)
    n = points.shape[0]

    normals = point_normals(points[:, :3], cfg)
    batch = VoxelBatch.collate([preprocess_sweep(points, cfg)], grid_of(cfg))
    mirrored_points = torch.from_numpy(mirror_y(raw)).to(device)
    steps = {
        "range image": lambda: project(points[:, :3], cfg.range_rows, cfg.range_cols, cfg.fov_up_deg, cfg.fov_down_deg),
        "normals (incl. range image)": lambda: point_normals(points[:, :3], cfg),
        "voxel means": lambda: voxelize(points, normals, grid_of(cfg), cfg.max_voxels),
        "total: normals + voxelisation": lambda: preprocess_sweep(points, cfg),
        "mirror image of the voxels": batch.mirrored_y,
    }
    peers = {
        "normals (incl. range image)": ("scipy cKDTree PCA, k=16", lambda: pca_normals(raw[:, :3])),
        "voxel means": ("NumPy unique + add.at", lambda: numpy_voxel_means(raw, normals.cpu().numpy(), cfg)),
        "mirror image of the voxels": (
            "preprocess the mirrored points",
            lambda: preprocess_sweep(mirrored_points, cfg),
        ),
    }
    rows = []
    for name, fn in steps.items():
        with PeakMemory(cuda) as memory:
            ms, _ = median_ms(fn, args.repeats, sync=sync)
        row = [name, ms, n / ms / 1e3, memory.cuda_peak_mb if cuda else memory.peak_mb, "", "", ""]
        if name in peers:
            label, peer = peers[name]
            peer_ms, _ = median_ms(peer, max(3, args.repeats // 5))
            row[4:] = [label, peer_ms, f"{peer_ms / ms:.1f}x"]
        rows.append(row)
    print_table(
        f"Preprocessing, KITTI 07/000000 ({n} points, grid {cfg.grid_shape} z-y-x, cap {cfg.max_voxels}); "
        f"{machine_line()}, {device}",
        [
            "step",
            "ms",
            "Mpoints/s",
            "peak CUDA MB" if cuda else "peak MB (RSS added)",
            "peer",
            "peer ms",
            "peer / ours",
        ],
        rows,
    )
    print("target: normals + voxelisation <= 20 ms on 2 CPU cores")


if __name__ == "__main__":
    main()
