"""The road network: a jittered grid of straight roads in *grid coordinates* (u, v), bent into the
world by a smooth warp, so roads curve gently and meet at varied angles.

Grid lines `u = U_i` (axis 0, roads running along v) and `v = V_j` (axis 1, roads running along u)
are infinite; every attribute of a line (position, lanes, widths, markings) and of a block (its
district) is a hash of its index, so any part of the town is found without generating the rest.
The warp is `x = u + a(v)`, `y = v + b(u)` with small smooth a, b: straight grid roads become
curves of radius >= a few hundred metres, lengths change by a few percent, and it inverts by a
short fixed-point iteration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .profiles import DISTRICTS, DistrictStyle, Profile
from .random_streams import Stream, generator, hash_uniform

AXIS_U = 0  # lines u = U_i: roads along v
AXIS_V = 1  # lines v = V_j: roads along u
GUTTER = 0.35  # asphalt between the last lane and a curb where there is no parking lane


@dataclass
class CrossSection:
    """Cross-sections of one or many grid lines (arrays broadcast with the indices asked for)."""

    lanes: np.ndarray
    lane_width: np.ndarray
    median: np.ndarray
    parking: np.ndarray
    parking_width: np.ndarray
    sidewalk: np.ndarray
    curb_height: np.ndarray
    shoulder: np.ndarray
    markings: np.ndarray

    @property
    def lanes_edge(self) -> np.ndarray:
        """Distance from the line's centre to the outer edge of its driving lanes."""
        return self.median / 2 + self.lanes * self.lane_width

    @property
    def curb_offset(self) -> np.ndarray:
        """Distance from the centre to the curb, beside blocks with curbs."""
        return self.lanes_edge + np.where(self.parking, self.parking_width, GUTTER)

    @property
    def shoulder_edge(self) -> np.ndarray:
        """Distance from the centre to the edge of the asphalt, beside blocks without curbs."""
        return self.lanes_edge + self.shoulder

    def road_edge(self, curbs: np.ndarray) -> np.ndarray:
        return np.where(curbs, self.curb_offset, self.shoulder_edge)

    def lane_centre(self, lane: np.ndarray | int) -> np.ndarray:
        """Offset of lane k (0 next to the centre) to the right of the centre line."""
        return self.median / 2 + (np.asarray(lane) + 0.5) * self.lane_width


def _between(u: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    return bounds[0] + u * (bounds[1] - bounds[0])


UNIQUE_ABOVE = 64  # look-ups over more blocks than this hash each distinct block once
LINE_CACHE = 100_000  # remembered grid lines per axis (a few hundred bytes each)


def unique_inverse(index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(index, return_inverse=True) in O(n) for integers of a small span (line and block
    indices of one sweep's hits span a few values)."""
    index = np.asarray(index, dtype=np.int64).ravel()
    if index.size == 0:
        return index, index
    low = index.min()
    span = int(index.max() - low) + 1
    if span > 4 * index.size + 1024:
        return np.unique(index, return_inverse=True)
    shifted = index - low
    present = np.flatnonzero(np.bincount(shifted, minlength=span))
    table = np.empty(span, dtype=np.int64)
    table[present] = np.arange(len(present))
    return present + low, table[shifted]


_SECTION_FIELDS = tuple(CrossSection.__dataclass_fields__)


class RoadGrid:
    def __init__(self, profile: Profile, seed: int, sequence: int):
        self.profile = profile
        self.seed, self.sequence = seed, sequence
        self.spacing = np.asarray(profile.block_size, dtype=np.float64)
        rng = generator(seed, sequence, Stream.GRID)
        a, length = profile.bend_amplitude, profile.bend_wavelength
        # two sinusoids per axis: a(v) bends the lines along v, b(u) those along u
        self.bend_amplitude = np.array([[a, 0.5 * a], [a, 0.5 * a]])
        self.bend_wavenumber = 2.0 * np.pi / (length * np.array([[1.0, 0.55], [0.9, 0.5]]))
        self.bend_phase = rng.uniform(0.0, 2.0 * np.pi, (2, 2))
        self.district_angles = rng.uniform(0.0, np.pi, 2)
        self.district_phases = rng.uniform(0.0, 2.0 * np.pi, 2)
        self.districts: tuple[DistrictStyle, ...] = tuple(DISTRICTS[name] for name in profile.districts)
        self._line_cache: tuple[dict, dict] = ({}, {})

    # --- grid lines -------------------------------------------------------------------------
    def _hash(self, channel: int, *indices) -> np.ndarray:
        return hash_uniform(self.seed, self.sequence, Stream.GRID, channel, *indices)

    def line_position(self, axis, index) -> np.ndarray:
        index = np.asarray(index, dtype=np.int64)
        axis = np.asarray(axis, dtype=np.int64)
        if axis.ndim:  # one axis per index: look up the two axes apart
            out = np.empty(index.shape)
            for a in (AXIS_U, AXIS_V):
                out[axis == a] = self.line_position(a, index[axis == a])
            return out
        return self._line_rows(int(axis), index)[..., 0]

    def _line_rows(self, axis: int, index: np.ndarray) -> np.ndarray:
        """[..., 1 + fields] rows (position, then the cross-section fields) of lines `index`,
        hashed once per line and remembered: sweeps ask about the same few lines again and again."""
        unique, inverse = unique_inverse(index)
        cache = self._line_cache[axis]
        missing = [k for k in unique.tolist() if k not in cache]
        if missing:
            if len(cache) > LINE_CACHE:
                cache.clear()
            fresh = np.asarray(missing, dtype=np.int64)
            jitter = (2.0 * self._hash(1, axis, fresh) - 1.0) * self.profile.line_jitter
            section = self._section(axis, fresh)
            rows = np.stack(
                [(fresh + jitter) * self.spacing[axis]]
                + [np.asarray(getattr(section, name), dtype=np.float64) for name in _SECTION_FIELDS],
                1,
            )
            cache.update(zip(missing, rows))
        table = (
            np.stack([cache[k] for k in unique.tolist()]) if len(unique) else np.zeros((0, 1 + len(_SECTION_FIELDS)))
        )
        return table[inverse].reshape(index.shape + (table.shape[1],))

    def cell_index(self, axis: int, coord) -> np.ndarray:
        """The i with U_i <= coord < U_{i+1} (jitter below half a block keeps it among 3 candidates)."""
        coord = np.asarray(coord, dtype=np.float64)
        base = np.floor(coord / self.spacing[axis]).astype(np.int64)
        bases, inverse = unique_inverse(base)
        inverse = inverse.reshape(base.shape)
        index = base - 1
        for step in (0, 1):
            position = self.line_position(axis, bases + step)[inverse]
            index = np.where(position <= coord, base + step, index)
        return index

    def section(self, axis: int, index) -> CrossSection:
        rows = self._line_rows(axis, np.asarray(index, dtype=np.int64))
        fields = {name: rows[..., 1 + k] for k, name in enumerate(_SECTION_FIELDS)}
        fields["lanes"] = fields["lanes"].astype(np.int64)
        fields["parking"] = fields["parking"] > 0.5
        fields["markings"] = fields["markings"] > 0.5
        return CrossSection(**fields)

    def _section(self, axis: int, index: np.ndarray) -> CrossSection:
        road = self.profile.road
        h = lambda channel: self._hash(10 + channel, axis, index)  # noqa: E731
        cumulative = np.cumsum(road.lane_probabilities)
        lane_choice = np.searchsorted(cumulative, h(0) * cumulative[-1], side="right")
        lanes = np.asarray(road.lanes_per_direction)[np.minimum(lane_choice, len(cumulative) - 1)]
        return CrossSection(
            lanes=lanes,
            lane_width=_between(h(1), road.lane_width),
            median=_between(h(2), road.median_width),
            parking=h(3) < road.parking_probability,
            parking_width=np.full(index.shape, road.parking_width),
            sidewalk=_between(h(4), road.sidewalk_width),
            curb_height=_between(h(5), road.curb_height),
            shoulder=_between(h(6), road.shoulder_width),
            markings=h(7) < road.centre_line_probability,
        )

    # --- blocks -----------------------------------------------------------------------------
    def district(self, i, j) -> np.ndarray:
        """Index into `self.districts` of block (i, j): a smooth field, so districts change slowly."""
        i, j = np.broadcast_arrays(np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64))
        n = len(self.districts)
        if n == 1:
            return np.zeros(i.shape, dtype=np.int64)
        if i.size <= UNIQUE_ABOVE:
            return self._district(i, j)
        i0, j0 = i.min(), j.min()  # one look-up per distinct block
        width = int(j.max() - j0) + 1
        blocks, inverse = unique_inverse((i - i0) * width + (j - j0))
        return self._district(blocks // width + i0, blocks % width + j0)[inverse].reshape(i.shape)

    def _district(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        n = len(self.districts)
        uc = 0.5 * (self.line_position(AXIS_U, i) + self.line_position(AXIS_U, i + 1))
        vc = 0.5 * (self.line_position(AXIS_V, j) + self.line_position(AXIS_V, j + 1))
        wavelength = self.profile.district_wavelength
        field = 0.0
        for k, (weight, scale) in enumerate(((0.7, 1.0), (0.35, 0.6))):
            angle = self.district_angles[k]
            along = uc * np.cos(angle) + vc * np.sin(angle)
            field = field + weight * np.sin(2 * np.pi * along / (wavelength * scale) + self.district_phases[k])
        field = field + 0.3 * (2 * self._hash(30, i, j) - 1)
        return np.clip(np.floor((field + 1.0) / 2.0 * n), 0, n - 1).astype(np.int64)

    def district_style(self, i: int, j: int) -> DistrictStyle:
        return self.districts[int(self.district(i, j))]

    def has_curbs(self, i, j) -> np.ndarray:
        curbs = np.array([d.curbs for d in self.districts])
        return curbs[self.district(i, j)]

    # --- warp -------------------------------------------------------------------------------
    def _bend(self, which: int, coord: np.ndarray, derivative: bool = False) -> np.ndarray:
        (a0, a1), (k0, k1), (p0, p1) = self.bend_amplitude[which], self.bend_wavenumber[which], self.bend_phase[which]
        c = np.asarray(coord, dtype=np.float64)
        if derivative:
            return a0 * k0 * np.cos(k0 * c + p0) + a1 * k1 * np.cos(k1 * c + p1)
        return a0 * np.sin(k0 * c + p0) + a1 * np.sin(k1 * c + p1)

    @property
    def max_shear(self) -> float:
        """The largest |da/dv| or |db/du|: grid distances are at most 1 / (1 - max_shear) times the
        world distances they map to."""
        return float(max((self.bend_amplitude[k] * self.bend_wavenumber[k]).sum() for k in (0, 1)))

    def to_world(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        u, v = np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)
        return u + self._bend(0, v), v + self._bend(1, u)

    def to_grid(self, x, y, iterations: int = 5) -> tuple[np.ndarray, np.ndarray]:
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        v = y
        for _ in range(iterations):  # a contraction: |a'| |b'| is a few percent
            u = x - self._bend(0, v)
            v = y - self._bend(1, u)
        return x - self._bend(0, v), v

    def jacobian(self, u, v) -> np.ndarray:
        """d(x, y)/d(u, v) as [..., 2, 2]."""
        u, v = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))
        J = np.zeros(u.shape + (2, 2))
        J[..., 0, 0] = 1.0
        J[..., 1, 1] = 1.0
        J[..., 0, 1] = self._bend(0, v, derivative=True)
        J[..., 1, 0] = self._bend(1, u, derivative=True)
        return J

    def world_yaw(self, u, v, grid_yaw) -> np.ndarray:
        """Heading in the world of a direction `grid_yaw` (radians) at grid point (u, v)."""
        J = self.jacobian(u, v)
        grid_yaw = np.asarray(grid_yaw, dtype=np.float64)
        dx = J[..., 0, 0] * np.cos(grid_yaw) + J[..., 0, 1] * np.sin(grid_yaw)
        dy = J[..., 1, 0] * np.cos(grid_yaw) + J[..., 1, 1] * np.sin(grid_yaw)
        return np.arctan2(dy, dx)
