"""Can a later refinement pass warp the previous sweep's BEV map instead of encoding the moved sweep?

A refinement pass moves the previous sweep by the motion found so far, encodes it again and reads
what is left. Here the pass instead resamples the previous sweep's BEV map (bilinear, the yaw
and the x-y translation of the motion so far) and moves its voxels for the flow readout, so a
pass costs a reading and no encoding. Every other argument goes to the `selfvoxelo` command line,
whose `net` readings then refine this way:

    python research/warped_refinement.py benchmark --data ROOT --sequences 00 01 --methods net \\
        --option refine_passes=2 --option mirror_average=false --out DIR --quiet
"""

from __future__ import annotations

import sys

import numpy as np
import torch
import torch.nn.functional as F

import selfvoxelo.inference as inference
from selfvoxelo.geometry import MIRROR_Y, nearest_rotation
from selfvoxelo.model.network import ENCODER_STRIDE
from selfvoxelo.preprocess import VoxelBatch
from selfvoxelo.preprocess.voxelize import VoxelGrid

Motion = tuple[np.ndarray, np.ndarray]


def cell_centres(grid: VoxelGrid, H: int, W: int) -> tuple[torch.Tensor, torch.Tensor]:
    """x [W] and y [H] of the BEV cells' centres, metres: cell j is centred on voxel 8 j."""
    size, lo = grid.voxel_size, grid.extent_min
    x = lo[0] + (torch.arange(W, dtype=torch.float32) * ENCODER_STRIDE + 0.5) * size[0]
    y = lo[1] + (torch.arange(H, dtype=torch.float32) * ENCODER_STRIDE + 0.5) * size[1]
    return x, y


def warp_bev(bev: torch.Tensor, grid: VoxelGrid, motions: list[Motion]) -> torch.Tensor:
    """[copies, C, H, W] maps as the sweeps moved by x -> R x + t (one motion a copy) would give
    them: each cell q reads the old map at R^T (q - t), planar; zeros outside."""
    _, _, H, W = bev.shape
    x, y = cell_centres(grid, H, W)
    qy, qx = torch.meshgrid(y, x, indexing="ij")
    size, lo = grid.voxel_size, grid.extent_min
    samples = []
    for R, t in motions:
        c, s = float(R[0, 0]), float(R[1, 0])
        dx, dy = qx - float(t[0]), qy - float(t[1])
        px, py = c * dx + s * dy, -s * dx + c * dy
        jx = ((px - lo[0]) / size[0] - 0.5) / ENCODER_STRIDE
        jy = ((py - lo[1]) / size[1] - 0.5) / ENCODER_STRIDE
        samples.append(torch.stack([2 * jx / (W - 1) - 1, 2 * jy / (H - 1) - 1], dim=-1))
    moved = F.grid_sample(bev.float(), torch.stack(samples), mode="bilinear", align_corners=True)
    return moved.to(bev.dtype).contiguous(memory_format=torch.channels_last)


def moved_voxels(voxels: VoxelBatch, motions: list[Motion]) -> VoxelBatch:
    """The voxel means and normals moved (one motion a sweep), on the cells they move into; voxels
    that leave the grid are dropped. Only the flow readout reads them."""
    features, batch = voxels.features.clone(), voxels.coords[:, 0]
    for b, (R, t) in enumerate(motions):
        rows = batch == b
        R_, t_ = torch.as_tensor(R, dtype=features.dtype), torch.as_tensor(t, dtype=features.dtype)
        features[rows, :3] = features[rows, :3] @ R_.T + t_
        features[rows, 3:6] = features[rows, 3:6] @ R_.T
    grid = voxels.grid
    cell = torch.floor((features[:, :3] - torch.tensor(grid.extent_min)) / torch.tensor(grid.voxel_size)).long()
    nz, ny, nx = grid.shape
    inside = (cell >= 0).all(1) & (cell[:, 0] < nx) & (cell[:, 1] < ny) & (cell[:, 2] < nz)
    coords = torch.stack([batch.long(), cell[:, 2], cell[:, 1], cell[:, 0]], 1).to(torch.int32)
    return VoxelBatch(features[inside], coords[inside], voxels.counts[inside], voxels.batch_size, grid)


def warped_motion(self, prev, curr, timer=None):
    """`MotionPredictor.motion` with warped later passes (their time counts as regression)."""
    R, t = self.read_once(prev, curr, timer)
    for _ in range(self.settings.refine_passes - 1):
        with (timer or inference.NO_TIMER).stage("regression"):
            motions = [(R, t)]
            if self.settings.mirror_average:  # the mirror copy moves by the mirrored motion
                motions.append((MIRROR_Y[:3, :3] @ R @ MIRROR_Y[:3, :3], MIRROR_Y[:3, :3] @ t))
            voxels = moved_voxels(prev.voxels, motions)
            moved = inference.EncodedSweep(prev.points, voxels, warp_bev(prev.bev, prev.voxels.grid, motions))
        dR, dt = self.read_once(moved, curr, timer)
        R, t = nearest_rotation(dR @ R), dR @ t + dt
    return R, t


def main() -> int:
    inference.MotionPredictor.motion = warped_motion
    from selfvoxelo.cli import main as cli

    return cli(sys.argv[1:])


if __name__ == "__main__":
    sys.exit(main())
