"""Spherical range image of a sweep: which pixel each point falls in, and which point owns a pixel.

Rows come from each point's **elevation** (uniform bins between `fov_down_deg` and `fov_up_deg`),
not from the order of the points in the file. KITTI `.bin` files carry no ring field, and a ring
recovered from scan order (azimuth wrap-arounds) breaks as soon as points are filtered, merged or
shuffled; the network must give the same output for any order of the same points, so everything
here is a function of geometry alone. Columns come from the azimuth.

Several points can fall in one pixel; the nearest (smallest range) owns it, ties (KITTI coordinates
are millimetre-quantised, equal float ranges happen) going to the smallest x, so the owner does not
depend on point order either. Owners are the neighbours every point of the adjacent pixels sees
when its normal is computed (`normals.py`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

EMPTY = -1


@dataclass(frozen=True)
class RangeImage:
    rows: int
    cols: int
    row: torch.Tensor  # [N] int64 pixel row of each point (0 = highest elevation)
    col: torch.Tensor  # [N] int64 pixel column of each point
    owner: torch.Tensor  # [rows * cols] int64 index of the point that owns each pixel, or EMPTY

    @property
    def pixel(self) -> torch.Tensor:
        return self.row * self.cols + self.col


def project(xyz: torch.Tensor, rows: int, cols: int, fov_up_deg: float, fov_down_deg: float) -> RangeImage:
    """Project [N, 3] points into a rows x cols image; points outside the vertical field are clamped
    to the first or last row (HDL-64E points above +2 deg exist close to the car)."""
    # float32 (the owner key reads its bits), as contiguous planes (trig on strided columns is slow)
    x, y, z = xyz.float().t().contiguous()
    horizontal = torch.hypot(x, y)
    rng = torch.hypot(horizontal, z)
    up, down = math.radians(fov_up_deg), math.radians(fov_down_deg)
    elevation = torch.atan2(z, horizontal)
    row = ((up - elevation) * (rows / (up - down))).floor_().clamp_(0, rows - 1).long()
    azimuth = torch.atan2(y, x)  # (-pi, pi]; column 0 looks backwards, the centre column forwards
    col = ((math.pi - azimuth) * (cols / (2 * math.pi))).floor_().long().remainder_(cols)
    pixel = row * cols + col
    # The nearest point of a pixel owns it: one int64 key per point orders by range, then by x
    # (float bits of a positive float order as the float does; x's bits are made monotone).
    x_bits = x.view(torch.int32).long()
    x_order = torch.where(x_bits >= 0, x_bits + (1 << 31), -1 - x_bits)  # in [0, 2^32)
    key = (rng.view(torch.int32).long() << 32) | x_order
    first = torch.full((rows * cols,), torch.iinfo(torch.long).max, dtype=torch.long, device=xyz.device)
    first.scatter_reduce_(0, pixel, key, reduce="amin")
    is_owner = key == first.index_select(0, pixel)
    # Only exact duplicates tie on the key, and any of them gives the same neighbour: the highest
    # index wins, by a scatter (faster on CPU than nonzero + masked indexing)
    candidate = torch.where(is_owner, torch.arange(len(key), device=xyz.device), EMPTY)
    owner = torch.full((rows * cols,), EMPTY, dtype=torch.long, device=xyz.device)
    owner.scatter_reduce_(0, pixel, candidate, reduce="amax")
    return RangeImage(rows, cols, row, col, owner)
