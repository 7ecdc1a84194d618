"""LOAM's features (Zhang and Singh, RSS 2014, sec. V-A): edge and planar points of a sweep, chosen
by the smoothness of each ring around them.

A ring is one laser's revolution. KITTI's `.bin` files carry no ring index, but they store the
lasers one after another, each a revolution in increasing azimuth from the same start, so the
azimuth unwrapped along the file counts the rings (`rings: order`; the simulator writes the same
order). Points in another
order get the HDL-64E laser whose beam passes nearest in elevation, from where the laser leaves
the head (`rings: elevation`, `hdl64.lasers_by_elevation`); that is coarse on sweeps compensated
for the car's motion at speed, as the compensation moves near points off their laser's curve.
The smoothness of a point is A-LOAM's: the squared norm of the sum of its ten ring neighbours'
offsets from it. Each ring is cut into `sectors` of equal length, so that features spread around
the car; in each, the sharpest local maxima above `edge_threshold` are edges and the smoothest local
minima below it are planar points. The less strict sets (more edges, every smooth point) are the
next sweep's and the map's targets, as in LOAM.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import small_gicp
from scipy.ndimage import maximum_filter1d, minimum_filter1d

from ..geometry import voxel_keys
from ..hdl64 import lasers_by_elevation

HALF_WINDOW = 5  # ring neighbours on each side of a point in its smoothness
MAX_GAP_DEG = 1.0  # six of the HDL-64E's 0.17 deg columns
START_JITTER_TURNS = 0.05 / 360  # a laser may start this far before the first; under half a column


@dataclass(frozen=True)
class FeatureSettings:
    rings: str = "order"  # "order" or "elevation"
    sectors: int = 6
    edge_threshold: float = 0.1
    edges_per_sector: int = 2
    less_sharp_per_sector: int = 20
    planes_per_sector: int = 4
    min_range_m: float = 1.0
    less_flat_voxel_m: float = 0.2
    exclude_unreliable: bool = True


@dataclass(frozen=True)
class Features:
    """A sweep's features: xyz [N, 3] and ring [N] of each set."""

    edges: np.ndarray
    edge_rings: np.ndarray
    planes: np.ndarray
    plane_rings: np.ndarray
    less_sharp: np.ndarray
    less_sharp_rings: np.ndarray
    less_flat: np.ndarray
    less_flat_rings: np.ndarray


def rings_by_order(points: np.ndarray) -> np.ndarray:
    """Ring of each point from the order of the points: the azimuth, unwrapped along the whole
    sweep, grows by one turn a laser, as each laser fires one revolution from the same azimuth."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    turns = np.unwrap(np.arctan2(points[:, 1], points[:, 0])) / (2 * np.pi)
    return np.floor(turns - turns[0] + START_JITTER_TURNS).astype(np.int64)


def extract_features(points: np.ndarray, settings: FeatureSettings) -> Features:
    """Edge and planar points of a sweep (float32 [N, >=3]), in its order or by elevation."""
    xyz = np.asarray(points[:, :3], dtype=np.float64)
    xyz = xyz[np.linalg.norm(xyz, axis=1) >= settings.min_range_m]
    ring = rings_by_order(xyz) if settings.rings == "order" else lasers_by_elevation(xyz)
    if settings.rings != "order":
        order = np.lexsort((np.arctan2(xyz[:, 1], xyz[:, 0]), ring))
        xyz, ring = xyz[order], ring[order]
    n, w = len(xyz), HALF_WINDOW
    # a ring's unbroken runs: where a ring ends, or its next return is more than MAX_GAP_DEG on (the
    # sky, the car's own shadow), smoothness has no neighbours, else a gap's two sides look like
    # edges that move with the sensor
    azimuth = np.arctan2(xyz[:, 1], xyz[:, 0])
    gap = np.abs(np.angle(np.exp(1j * np.diff(azimuth)))) > np.radians(MAX_GAP_DEG)
    breaks = np.concatenate([[True], (ring[1:] != ring[:-1]) | gap]) if n else np.zeros(0, bool)
    starts = np.flatnonzero(breaks)
    lengths = np.diff(np.concatenate([starts, [n]]))
    position = np.arange(n) - np.repeat(starts, lengths)
    length = np.repeat(lengths, lengths)
    inner = (position >= w) & (position < length - w)
    # each point's window i-w..i+w summed from prefix sums C (C[k]: the first k points), padded
    # so that P[i + w] = C[i]; outside a ring's inner part the sums are not used
    prefix = np.pad(np.cumsum(np.vstack([np.zeros((1, 3)), xyz]), axis=0), ((w, w), (0, 0)), mode="edge")
    window = prefix[2 * w + 1 :][:n] - prefix[:n]
    curvature = np.where(inner, np.sum((window - (2 * w + 1) * xyz) ** 2, axis=1), np.nan)
    turn_share = (azimuth + np.pi) / (2 * np.pi)
    sector = ring * settings.sectors + np.minimum(
        (turn_share * settings.sectors).astype(np.int64), settings.sectors - 1
    )
    valid = inner & np.isfinite(curvature)
    c = np.where(valid, curvature, -np.inf)
    local_max = valid & (c >= maximum_filter1d(c, 2 * w + 1, mode="constant", cval=-np.inf))
    c_min = np.where(valid, curvature, np.inf)
    local_min = valid & (c_min <= minimum_filter1d(c_min, 2 * w + 1, mode="constant", cval=np.inf))
    reliable = (valid & ~_unreliable(xyz, ring)) if settings.exclude_unreliable else valid
    sharp = reliable & local_max & (curvature > settings.edge_threshold)
    flat = valid & (curvature < settings.edge_threshold)
    edges = _best_per_sector(sharp, -curvature, sector, settings.edges_per_sector)
    less_sharp = _best_per_sector(sharp, -curvature, sector, settings.less_sharp_per_sector)
    planes = _best_per_sector(reliable & flat & local_min, curvature, sector, settings.planes_per_sector)
    less_flat = _downsampled(np.flatnonzero(flat & ~less_sharp), xyz, settings.less_flat_voxel_m)
    return Features(
        xyz[edges],
        ring[edges],
        xyz[planes],
        ring[planes],
        xyz[less_sharp],
        ring[less_sharp],
        xyz[less_flat],
        ring[less_flat],
    )


def _unreliable(xyz: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """LOAM's two kinds of points that are no features (sec. V-A, Fig. 4): on a surface nearly
    parallel to the beam (both ring neighbours far for the range), and on the far side of a depth
    jump, whose edge is a shadow that moves with the sensor. Thresholds from LOAM's own code."""
    n = len(xyz)
    if n < 2:
        return np.zeros(n, dtype=bool)
    r = np.linalg.norm(xyz, axis=1)
    forward = np.zeros(n)
    forward[:-1] = np.sum(np.diff(xyz, axis=0) ** 2, axis=1)
    backward = np.roll(forward, 1)
    parallel = (forward > 2e-4 * r**2) & (backward > 2e-4 * r**2)
    nxt, r_next = np.roll(xyz, -1, axis=0), np.roll(r, -1)
    jump = (forward > 0.1) & (ring == np.roll(ring, -1))
    jump[-1] = False
    farther = r > r_next  # this point is behind the next one: its side is the shadow
    ratio = np.where(farther, r_next / r, r / np.maximum(r_next, 1e-9))[:, None]
    gap = np.where(farther[:, None], nxt - xyz * ratio, nxt * ratio - xyz)
    occluding = jump & (np.linalg.norm(gap, axis=1) / np.where(farther, r_next, r) < 0.1)
    span = HALF_WINDOW + 1
    behind = np.convolve(occluding & farther, np.ones(span))[span - 1 : span - 1 + n] > 0  # i-5..i
    ahead = np.zeros(n, dtype=bool)  # i+1..i+6
    ahead[1:] = np.convolve(occluding & ~farther, np.ones(span))[: n - 1] > 0
    return parallel | behind | ahead


def _best_per_sector(candidates: np.ndarray, key: np.ndarray, sector: np.ndarray, count: int) -> np.ndarray:
    """Mask of the `count` candidates with the smallest key in each sector."""
    index = np.flatnonzero(candidates)
    order = index[np.lexsort((key[index], sector[index]))]
    groups = sector[order]
    first = np.flatnonzero(np.concatenate([[True], groups[1:] != groups[:-1]]))
    rank = np.arange(len(order)) - np.repeat(first, np.diff(np.concatenate([first, [len(order)]])))
    mask = np.zeros(len(candidates), dtype=bool)
    mask[order[rank < count]] = True
    return mask


def _downsampled(index: np.ndarray, xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """One of `index` per occupied voxel (the first), as indices into xyz."""
    if len(index) == 0:
        return index
    _, first = np.unique(voxel_keys(xyz[index], voxel_m), return_index=True)
    return np.sort(index[first])


def downsample(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """Voxel-grid centroids of a feature cloud (the map's resolution)."""
    if len(xyz) == 0:
        return xyz
    return np.asarray(small_gicp.voxelgrid_sampling(xyz, voxel_m).points())[:, :3]
