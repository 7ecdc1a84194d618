"""From ray hits to measured returns: surface texture, detection, range noise and reflectance.

- Texture: ground hits become asphalt (with patchy albedo), lane markings (centre, lane and edge
  lines, dashed where they are) or grass, by where they fall on the road grid; sidewalk-slab hits
  become paving or lawn; facade hits inside a window of the floor/bay pattern become glass.
- Detection: a return is seen when the received power albedo * cos(incidence)^GAMMA / r^2 clears
  the detector's threshold (a soft one): dark, far or grazing surfaces drop out (HDL-64E specs:
  ~50 m on 10 % pavement, ~120 m on 80 % targets), glass mostly swallows the beam, and a share
  of returns is lost at random. Rays that hit nothing (the sky) or beyond the maximum range give
  no return.
- Range: Gaussian noise along the beam, plus a penetration depth into foliage, and behind glass
  (the beams that pass a window or a car's glass come back from inside).
- Reflectance: albedo, a little dimmer at grazing incidence, dimming beyond ~20 m as KITTI's does
  (its far returns are dark), with multiplicative noise; retro-reflectors (signs, markings) stay
  bright at any angle. Values in [0, 0.99] in steps of 0.01, like KITTI's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .block_layout import block_rect
from .materials import LABEL, RESPONSE, Label, Material, Response, albedo
from .random_streams import Stream, hash_uniform
from .road_grid import AXIS_U, AXIS_V, CrossSection, RoadGrid
from .sensor import SensorConfig

GAMMA = 0.5  # incidence exponent of the received power
POWER_THRESHOLD = 4.0e-5  # albedo / m^2 at 50 % detection (10 % at 50 m, 80 % at ~140 m)
THRESHOLD_WIDTH = 0.6  # softness of the threshold, in log-power
GRAZING_COS = 0.02
GLASS_SEEN = 0.6  # share of glass hits that return, from the glass or from just behind it
PENETRATION = {Material.FOLIAGE: 0.12, Material.GRASS: 0.02, Material.GLASS: 0.3}  # mean depth (m)
DIMMING = (20.0, 60.0, 0.3)  # reflectance falls linearly from 1x at 20 m to 0.3x at 80 m
MARKING_HALF_WIDTH = 0.07
DASH = (3.0, 9.0)  # town dashes: 3 m paint every 9 m
HIGHWAY_DASH = (6.0, 18.0)


@dataclass
class Hits:
    """What the return model needs about the rays that hit a surface."""

    distance: np.ndarray  # metres along the beam
    cos_incidence: np.ndarray
    point: np.ndarray  # [n, 3] world
    material: np.ndarray  # uint8
    albedo: np.ndarray  # float32
    label: np.ndarray  # uint16
    instance: np.ndarray  # uint16
    windows: np.ndarray  # [n, 6] float32


def _dashed(along: np.ndarray, dash: tuple[float, float]) -> np.ndarray:
    return np.mod(along, dash[1]) < dash[0]


@dataclass
class _Blocks:
    """Per hit: its block's rectangle, district and the cross-sections of the block's four lines
    (looked up once per distinct block)."""

    u: np.ndarray
    v: np.ndarray
    rect: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    lines_u: tuple[np.ndarray, np.ndarray]  # positions of the west and east lines
    lines_v: tuple[np.ndarray, np.ndarray]  # of the south and north lines
    sections_u: tuple[CrossSection, CrossSection]
    sections_v: tuple[CrossSection, CrossSection]
    district: np.ndarray


def _blocks(grid: RoadGrid, point: np.ndarray) -> _Blocks:
    u, v = grid.to_grid(point[:, 0], point[:, 1])
    i, j = grid.cell_index(AXIS_U, u), grid.cell_index(AXIS_V, v)
    keys, inverse = np.unique((i << 32) + (j & 0xFFFFFFFF), return_inverse=True)
    bi, bj = keys >> 32, (keys & 0xFFFFFFFF).astype(np.uint32).astype(np.int32).astype(np.int64)
    rect = tuple(r[inverse] for r in block_rect(grid, bi, bj))
    return _Blocks(
        u=u, v=v, rect=rect,
        lines_u=(grid.line_position(AXIS_U, bi)[inverse], grid.line_position(AXIS_U, bi + 1)[inverse]),
        lines_v=(grid.line_position(AXIS_V, bj)[inverse], grid.line_position(AXIS_V, bj + 1)[inverse]),
        sections_u=(grid.section(AXIS_U, bi).take(inverse), grid.section(AXIS_U, bi + 1).take(inverse)),
        sections_v=(grid.section(AXIS_V, bj).take(inverse), grid.section(AXIS_V, bj + 1).take(inverse)),
        district=grid.district(bi, bj)[inverse])


def _nearer(first: CrossSection, second: CrossSection, take_second: np.ndarray) -> CrossSection:
    return CrossSection(**{name: np.where(take_second, getattr(second, name), getattr(first, name))
                           for name in CrossSection.__dataclass_fields__})


def ground_texture(grid: RoadGrid, hits: Hits, select: np.ndarray) -> None:
    """Asphalt, markings or grass for the ground hits `select`."""
    if not select.any():
        return
    idx = np.flatnonzero(select)
    b = _blocks(grid, hits.point[idx])
    u, v = b.u, b.v
    u0, u1, v0, v1 = b.rect
    off_road = (u > u0) & (u < u1) & (v > v0) & (v < v1)
    patch = hash_uniform(grid.seed, grid.sequence, Stream.SWEEP, 7, np.floor(u / 1.5), np.floor(v / 1.5))
    material = np.full(len(idx), Material.ASPHALT, dtype=np.uint8)
    alb = albedo(Material.ASPHALT, 0.25 + 0.5 * patch)

    # the road a hit lies on: the nearer of the nearest u-line and the nearest v-line
    east = b.lines_u[1] - u < u - b.lines_u[0]
    north = b.lines_v[1] - v < v - b.lines_v[0]
    du = np.where(east, b.lines_u[1] - u, u - b.lines_u[0])
    dv = np.where(north, b.lines_v[1] - v, v - b.lines_v[0])
    sec_u, sec_v = _nearer(*b.sections_u, east), _nearer(*b.sections_v, north)
    in_junction = (du < sec_u.curb_offset + 1.0) & (dv < sec_v.curb_offset + 1.0)
    section = _nearer(sec_v, sec_u, du < dv)
    lateral = np.minimum(du, dv)
    along = np.where(du < dv, v, u)
    median, lanes, lane_w = section.median, section.lanes, section.lane_width
    highway = median > 0
    dash = np.where(highway, _dashed(along, HIGHWAY_DASH), _dashed(along, DASH))
    paint = (median == 0) & (lateral < MARKING_HALF_WIDTH) & dash  # centre line
    paint |= highway & (np.abs(lateral - (median / 2 - 0.2)) < MARKING_HALF_WIDTH)  # inner edge line
    for k in (1, 2):
        paint |= (lanes > k) & (np.abs(lateral - (median / 2 + k * lane_w)) < MARKING_HALF_WIDTH) & dash
    edge_line = (lanes > 1) | highway
    paint |= edge_line & (np.abs(lateral - (median / 2 + lanes * lane_w + 0.15)) < MARKING_HALF_WIDTH + 0.03)
    paint &= section.markings & ~in_junction & ~off_road
    material[paint] = Material.MARKING
    alb = np.where(paint, albedo(Material.MARKING, patch), alb)
    material[off_road] = Material.GRASS
    alb = np.where(off_road, albedo(Material.GRASS, patch), alb)
    hits.material[idx] = material
    hits.albedo[idx] = alb
    hits.label[idx] = LABEL[material]


def slab_texture(grid: RoadGrid, hits: Hits, select: np.ndarray) -> None:
    """Sidewalk paving within the sidewalk's width of the curb; lawn beyond it outside town centres."""
    if not select.any():
        return
    idx = np.flatnonzero(select)
    b = _blocks(grid, hits.point[idx])
    u, v = b.u, b.v
    u0, u1, v0, v1 = b.rect
    inside = np.stack([v - v0, u1 - u, v1 - v, u - u0], axis=-1)  # sides S, E, N, W
    walks = np.stack([b.sections_v[0].sidewalk, b.sections_u[1].sidewalk, b.sections_v[1].sidewalk,
                      b.sections_u[0].sidewalk], axis=-1)
    nearest = np.argmin(inside, axis=-1)
    depth = np.take_along_axis(inside, nearest[:, None], 1)[:, 0]
    walk = np.take_along_axis(walks, nearest[:, None], 1)[:, 0]
    paved_district = np.array([d.buildings == "facades" for d in grid.districts])[b.district]
    lawn = (depth > walk) & ~paved_district
    patch = hash_uniform(grid.seed, grid.sequence, Stream.SWEEP, 8, np.floor(u), np.floor(v))
    material = np.where(lawn, Material.GRASS, Material.PAVING).astype(np.uint8)
    hits.material[idx] = material
    hits.albedo[idx] = np.where(lawn, albedo(Material.GRASS, patch), albedo(Material.PAVING, patch))
    hits.label[idx] = np.where(lawn, Label.TERRAIN, Label.SIDEWALK)


def facade_texture(hits: Hits, select: np.ndarray) -> None:
    """Windows: glass in a floor-by-bay grid on facades."""
    w = hits.windows
    select = select & (w[:, 4] > 0)
    if not select.any():
        return
    idx = np.flatnonzero(select)
    w = w[idx].astype(np.float64)
    p = hits.point[idx]
    along = p[:, 0] * w[:, 0] + p[:, 1] * w[:, 1] - w[:, 2]
    height = p[:, 2] - w[:, 3]
    in_floor = np.mod(height, w[:, 4])
    in_bay = np.mod(along, w[:, 5]) / w[:, 5]
    glass = (height > 0.6) & (in_floor > 1.0) & (in_floor < 2.2) & (in_bay > 0.25) & (in_bay < 0.75) & (along > 1.0)
    hits.material[idx[glass]] = Material.GLASS
    hits.albedo[idx[glass]] = 0.06


def apply_textures(grid: RoadGrid, hits: Hits) -> None:
    ground_texture(grid, hits, hits.material == Material.GROUND)
    slab_texture(grid, hits, hits.material == Material.SLAB)
    facade_texture(hits, hits.material == Material.FACADE)


def measure(hits: Hits, config: SensorConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which hits return (mask), their measured range and reflectance."""
    n = len(hits.distance)
    response = RESPONSE[hits.material]
    cos = np.clip(hits.cos_incidence, 0.0, 1.0)
    r = np.maximum(hits.distance, 1.0)
    power = hits.albedo.astype(np.float64) * cos ** GAMMA / (r * r)
    with np.errstate(divide="ignore"):
        score = (np.log(np.maximum(power, 1e-30)) - np.log(POWER_THRESHOLD)) / THRESHOLD_WIDTH
    p_detect = 1.0 / (1.0 + np.exp(-score))
    p_detect = np.where(response == Response.RETROREFLECTIVE, np.maximum(p_detect, 0.98), p_detect)
    glass = response == Response.GLASS
    p_detect = np.where(glass, p_detect * GLASS_SEEN, p_detect)
    p_detect = p_detect * (1.0 - config.random_dropout)
    p_detect[cos < GRAZING_COS] = 0.0
    seen = rng.random(n) < p_detect
    seen &= (hits.distance <= config.max_range) & (hits.distance >= config.min_range)

    measured = hits.distance + rng.normal(0.0, config.range_noise, n)
    for material, depth in PENETRATION.items():
        m = hits.material == material
        measured[m] += rng.exponential(depth, int(m.sum()))

    shade = np.where(response == Response.RETROREFLECTIVE, 0.9 + 0.1 * cos, 0.75 + 0.25 * cos)
    start, span, floor = DIMMING
    dimming = np.clip(1.0 - (1.0 - floor) * (hits.distance - start) / span, floor, 1.0)
    reflectance = hits.albedo * shade * dimming * np.exp(rng.normal(0.0, 0.15, n))
    reflectance = np.clip(np.round(reflectance, 2), 0.0, 0.99)
    return seen, measured, reflectance
