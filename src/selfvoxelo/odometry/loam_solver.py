"""LOAM's residuals and their solver: edge points against lines, planar points against planes.

`Correspondences` holds, for each matched point, a line (a point on it and its direction) or a
plane (a point on it and its normal). Two ways to find them, as in LOAM:
- scan to scan (`ring_correspondences`, sec. V-B): an edge point's line runs through its nearest
  edge point of the previous sweep and the nearest one on a neighbouring ring; a planar point's
  plane through its nearest planar point, the nearest on the same ring and the nearest on a
  neighbouring ring;
- scan to map (`map_correspondences`, sec. VI): the five nearest map points, a line where their
  spread is one-dimensional and a plane where they lie on one.
`solve` moves the points' pose by Gauss-Newton steps on the Huber-weighted distances (A-LOAM's
robust loss), rotation vector and translation on the left, associations found again each round.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import reduce

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import apply_step

NEIGHBOURING_RINGS = 2.5  # A-LOAM's NEARBY_SCAN: a neighbouring ring is at most this many away
SCAN_MATCH_M = 5.0  # scan to scan: a nearest point farther than this is no match (A-LOAM's 25 m^2)
MAP_MATCH_M = 1.0  # scan to map: five neighbours within this, or no match (A-LOAM's 1 m^2)
CANDIDATES = 10  # nearest points searched for the second and third point of a scan-to-scan match


@dataclass(frozen=True)
class Correspondences:
    """Matched points [M, 3] (in the source frame), each against a line or a plane."""

    points: np.ndarray
    anchors: np.ndarray  # a point of each line or plane
    directions: np.ndarray  # a line's unit direction, or a plane's unit normal
    is_line: np.ndarray  # bool [M]

    @classmethod
    def empty(cls) -> Correspondences:
        z = np.zeros((0, 3))
        return cls(z, z, z, np.zeros(0, dtype=bool))

    def __len__(self) -> int:
        return len(self.points)

    def __add__(self, other: Correspondences) -> Correspondences:
        return Correspondences(
            *(
                np.concatenate([getattr(self, f), getattr(other, f)])
                for f in ("points", "anchors", "directions", "is_line")
            )
        )


@dataclass
class Target:
    """A cloud to match against, its rings (scan to scan only) and its k-d tree."""

    xyz: np.ndarray
    rings: np.ndarray | None = None

    def __post_init__(self):
        self.tree = cKDTree(self.xyz) if len(self.xyz) else None


def ring_correspondences(
    edges: np.ndarray, planes: np.ndarray, pose: np.ndarray, edge_target: Target, plane_target: Target
) -> Correspondences:
    """LOAM's scan-to-scan matches of this sweep's edges and planar points under `pose`."""
    found = Correspondences.empty()
    if len(edges) and edge_target.tree is not None and len(edge_target.xyz) >= 2:
        y = _moved(edges, pose)
        dist, idx = edge_target.tree.query(y, k=min(CANDIDATES, len(edge_target.xyz)))
        rings = edge_target.rings[idx]
        other = _first(np.abs(rings - rings[:, :1]) <= NEIGHBOURING_RINGS, rings != rings[:, :1])
        ok = (dist[:, 0] < SCAN_MATCH_M) & (other >= 0)
        j = idx[ok, 0]
        l_idx = idx[ok, np.maximum(other[ok], 0)]
        a, b = edge_target.xyz[j], edge_target.xyz[l_idx]
        direction = _unit(b - a)
        good = np.linalg.norm(b - a, axis=1) > 1e-6
        found = found + Correspondences(edges[ok][good], a[good], direction[good], np.ones(good.sum(), bool))
    if len(planes) and plane_target.tree is not None and len(plane_target.xyz) >= 3:
        y = _moved(planes, pose)
        dist, idx = plane_target.tree.query(y, k=min(CANDIDATES, len(plane_target.xyz)))
        rings = plane_target.rings[idx]
        near = np.abs(rings - rings[:, :1]) <= NEIGHBOURING_RINGS
        same = _first(rings == rings[:, :1], np.arange(idx.shape[1])[None, :] > 0)
        other = _first(near, rings != rings[:, :1])
        ok = (dist[:, 0] < SCAN_MATCH_M) & (same >= 0) & (other >= 0)
        rows = np.flatnonzero(ok)
        a = plane_target.xyz[idx[rows, 0]]
        b = plane_target.xyz[idx[rows, same[rows]]]
        c = plane_target.xyz[idx[rows, other[rows]]]
        normal = np.cross(b - a, c - a)
        good = np.linalg.norm(normal, axis=1) > 1e-9
        found = found + Correspondences(planes[rows][good], a[good], _unit(normal[good]), np.zeros(good.sum(), bool))
    return found


def map_correspondences(
    edges: np.ndarray, planes: np.ndarray, pose: np.ndarray, edge_map: Target, plane_map: Target
) -> Correspondences:
    """LOAM's scan-to-map matches (A-LOAM's laserMapping) of edges and planar points under `pose`."""
    found = Correspondences.empty()
    if len(edges) and edge_map.tree is not None and len(edge_map.xyz) >= 5:
        dist, idx = edge_map.tree.query(_moved(edges, pose), k=5)
        ok = dist[:, -1] < MAP_MATCH_M
        near = edge_map.xyz[idx[ok]]  # [M, 5, 3]
        centre = near.mean(axis=1)
        values, vectors = np.linalg.eigh(np.einsum("mki,mkj->mij", near - centre[:, None], near - centre[:, None]))
        line = values[:, 2] > 3 * values[:, 1]  # one direction dominates
        found = found + Correspondences(edges[ok][line], centre[line], vectors[line, :, 2], np.ones(line.sum(), bool))
    if len(planes) and plane_map.tree is not None and len(plane_map.xyz) >= 5:
        dist, idx = plane_map.tree.query(_moved(planes, pose), k=5)
        ok = dist[:, -1] < MAP_MATCH_M
        near = plane_map.xyz[idx[ok]]
        # the plane n.x + 1 = 0 through the five points by least squares, as A-LOAM fits it
        AtA = np.einsum("mki,mkj->mij", near, near)
        Atb = -near.sum(axis=1)
        n = np.linalg.solve(AtA + 1e-9 * np.eye(3), Atb[..., None])[..., 0]
        scale = np.linalg.norm(n, axis=1)
        unit = n / scale[:, None]
        offset = 1.0 / scale
        flat = np.all(np.abs(np.einsum("mki,mi->mk", near, unit) + offset[:, None]) < 0.2, axis=1)
        anchor = near.mean(axis=1)
        found = found + Correspondences(planes[ok][flat], anchor[flat], unit[flat], np.zeros(flat.sum(), bool))
    return found


def solve(pose: np.ndarray, matches: Correspondences, iterations: int, huber_m: float) -> np.ndarray:
    """`pose` after Gauss-Newton steps on the matches' Huber-weighted point-to-line and
    point-to-plane distances."""
    pose = pose.copy()
    for _ in range(iterations):
        y = _moved(matches.points, pose)
        offset = y - matches.anchors
        d = matches.directions
        lines, planes = matches.is_line, ~matches.is_line
        # a line's residual is the offset's part across it: (I - d d') offset, 3 rows
        across = offset - np.einsum("mi,mi->m", offset, d)[:, None] * d
        distance = np.where(lines, np.linalg.norm(across, axis=1), np.abs(np.einsum("mi,mi->m", offset, d)))
        weight = np.minimum(1.0, huber_m / np.maximum(distance, 1e-12))
        H, g = np.zeros((6, 6)), np.zeros(6)
        # planes: r = n' offset, J = [n', (y x n)']
        n, yp, wp = d[planes], y[planes], weight[planes]
        Jp = np.concatenate([n, np.cross(yp, n)], axis=1)
        rp = np.einsum("mi,mi->m", offset[planes], n)
        H += (Jp * wp[:, None]).T @ Jp
        g += (Jp * wp[:, None]).T @ rp
        # lines: r = P offset, J = P [I, -[y]x]; the rows of P are e_k - d_k d
        dl, yl, wl = d[lines], y[lines], weight[lines]
        if len(dl):
            P = np.eye(3)[None] - dl[:, :, None] * dl[:, None, :]  # [M, 3, 3]
            Jl = np.concatenate([P, np.cross(yl[:, None, :], P)], axis=2).reshape(-1, 6)
            rl = across[lines].reshape(-1)
            wl3 = np.repeat(wl, 3)
            H += (Jl * wl3[:, None]).T @ Jl
            g += (Jl * wl3[:, None]).T @ rl
        step = -np.linalg.solve(H + 1e-6 * np.eye(6), g)
        pose = apply_step(pose, step)
        if np.linalg.norm(step) < 1e-6:
            break
    return pose


def _moved(xyz: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return xyz @ pose[:3, :3].T + pose[:3, 3]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def _first(*masks: np.ndarray) -> np.ndarray:
    """Column of the first True of the masks' conjunction in each row, -1 where there is none."""
    both = reduce(np.logical_and, masks)
    return np.where(both.any(axis=1), both.argmax(axis=1), -1)
