"""Surface normals from the range image: cross products over the four neighbours (as LO-Net).

For a point p with neighbour vectors v_right, v_up, v_left, v_down to the owners of the adjacent
pixels (an empty neighbour pixel is looked past, up to `reach` pixels, because elevation bins do
not match the beams one to one), the normal is the sum of the cross products of consecutive
vectors, v_r x v_u + v_u x v_l + v_l x v_d + v_d x v_r, over the pairs whose both vectors are
valid. A vector is valid when its neighbour exists and lies within max(max_gap_m, max_gap_rel *
range(p)) of p: farther neighbours lie across a depth edge and would tilt the normal. Setting an
invalid vector to zero removes exactly the two products it is in, and the sum then equals
(v_r - v_l) x (v_u - v_d), one cross product per point. Normals are unit length and face the
sensor (n . p <= 0); a point with no valid pair gets the zero vector.

Every point gets its own normal (not its pixel owner's): a point hidden behind its pixel's owner
sits across a depth edge from it.
"""

from __future__ import annotations

import torch

from .range_image import EMPTY, RangeImage

# (row, column) steps in the order right, up, left, down (counter-clockwise in the image).
DIRECTIONS = ((0, 1), (-1, 0), (0, -1), (1, 0))


def neighbour_points(planes: torch.Tensor, image: RangeImage, reach: int) -> torch.Tensor:
    """[3, 4, rows * cols] coordinates of the nearest owned pixel right, up, left and down of each
    pixel (NaN where none lies within `reach`). Rows do not wrap; columns do (azimuth)."""
    owned = (image.owner != EMPTY).view(1, image.rows, image.cols)
    owner_xyz = planes.index_select(1, image.owner.clamp_min(0)).view(3, image.rows, image.cols)
    owner_xyz = torch.where(owned, owner_xyz, float("nan"))
    wrapped = torch.cat([owner_xyz[:, :, -reach:], owner_xyz, owner_xyz[:, :, :reach]], dim=2)
    blank = owner_xyz.new_full((3, reach, wrapped.shape[2]), float("nan"))
    padded = torch.cat([blank, wrapped, blank], dim=1)
    rows, cols = image.rows, image.cols
    found = []
    for d_row, d_col in DIRECTIONS:
        nearest = None
        for step in range(reach, 0, -1):  # nearer steps take precedence
            r0, c0 = reach + d_row * step, reach + d_col * step
            view = padded[:, r0 : r0 + rows, c0 : c0 + cols]
            nearest = view if nearest is None else torch.where(view[:1].isnan(), nearest, view)
        found.append(nearest.reshape(3, -1))
    return torch.stack(found, dim=1)


def range_image_normals(
    xyz: torch.Tensor, image: RangeImage, max_gap_m: float = 1.0, max_gap_rel: float = 0.1, reach: int = 2
) -> torch.Tensor:
    """[N, 3] unit normals facing the sensor (zeros where no pair of neighbours is valid)."""
    # Coordinates first ([3, 4, N]): elementwise work on contiguous planes is several times faster
    # on CPU than ops over a trailing axis of length 3.
    n = xyz.shape[0]
    planes = xyz.float().t().contiguous()  # [3, N]
    table = neighbour_points(planes, image, reach).view(12, -1)  # per pixel
    vectors = table.index_select(1, image.pixel).view(3, 4, n)
    vectors -= planes.unsqueeze(1)  # in place, as below: fewer [3, 4, N] temporaries
    length2 = vectors[0] * vectors[0]  # [4, N], NaN where none
    length2.addcmul_(vectors[1], vectors[1]).addcmul_(vectors[2], vectors[2])
    range2 = planes[0] * planes[0]
    range2.addcmul_(planes[1], planes[1]).addcmul_(planes[2], planes[2])
    limit = (range2 * max_gap_rel**2).clamp_min_(max_gap_m**2)
    valid = (length2 <= limit) & (length2 > 0)
    # zero the invalid vectors (NaN where no neighbour): a multiply by a 0/1 float mask is several
    # times faster on CPU than masked_fill_ with a broadcast boolean mask (docs/findings.md)
    vectors.nan_to_num_(0.0).mul_(valid.to(vectors.dtype))
    h = vectors[:, 0] - vectors[:, 2]  # right - left
    v = vectors[:, 1] - vectors[:, 3]  # up - down
    normal = torch.stack([h[1] * v[2] - h[2] * v[1], h[2] * v[0] - h[0] * v[2], h[0] * v[1] - h[1] * v[0]])
    facing = (normal * planes).sum(0)
    scale = torch.where(facing > 0, -1.0, 1.0) / (normal * normal).sum(0).sqrt().clamp_min(1e-12)
    return (normal * scale).t()
