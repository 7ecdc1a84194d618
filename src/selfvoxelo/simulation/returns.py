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

from .materials import LABEL, RESPONSE, Label, Material, Response, albedo
from .random_streams import Stream, hash_uniform
from .road_grid import AXIS_U, AXIS_V, LineTable, RoadGrid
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
    surface: np.ndarray  # [n, 6] float32: the face's surface frame (see primitives.MeshPart)


def _dashed(along: np.ndarray, dash: tuple[float, float]) -> np.ndarray:
    return np.mod(along, dash[1]) < dash[0]


@dataclass
class _RoadFrame:
    """Where ground hits lie on the road grid: grid coordinates, distances to the nearest u-line and
    v-line, those lines' cross-section fields, and whether their block has curbs."""

    u: np.ndarray
    v: np.ndarray
    du: np.ndarray
    dv: np.ndarray
    line_u: dict[str, np.ndarray]
    line_v: dict[str, np.ndarray]
    curbs: np.ndarray
    district: np.ndarray


def _road_frame(grid: RoadGrid, hits: Hits, idx: np.ndarray, fields: tuple[str, ...]) -> _RoadFrame:
    frame = hits.surface[idx].astype(np.float64)  # the face's affine map world -> grid
    x, y = hits.point[idx, 0], hits.point[idx, 1]
    u = frame[:, 0] * x + frame[:, 1] * y + frame[:, 2]
    v = frame[:, 3] * x + frame[:, 4] * y + frame[:, 5]
    lines_u, lines_v = LineTable(grid, AXIS_U, u), LineTable(grid, AXIS_V, v)
    west, east = lines_u.position[lines_u.cell], lines_u.position[lines_u.cell + 1]
    south, north = lines_v.position[lines_v.cell], lines_v.position[lines_v.cell + 1]
    to_east, to_north = east - u < u - west, north - v < v - south
    near_u, near_v = lines_u.cell + to_east, lines_v.cell + to_north
    bi = lines_u.first + np.arange(len(lines_u.position))[:, None]
    bj = lines_v.first + np.arange(len(lines_v.position))[None, :]
    district = grid.district(*np.broadcast_arrays(bi, bj))[lines_u.cell, lines_v.cell]
    curbs = np.array([d.curbs for d in grid.districts])[district]
    return _RoadFrame(u=u, v=v, du=np.where(to_east, east - u, u - west), dv=np.where(to_north, north - v, v - south),
                      line_u={n: lines_u.field(n, near_u) for n in fields},
                      line_v={n: lines_v.field(n, near_v) for n in fields}, curbs=curbs, district=district)


def ground_texture(grid: RoadGrid, hits: Hits, select: np.ndarray) -> None:
    """Asphalt, markings or grass for the ground hits `select`."""
    if not select.any():
        return
    idx = np.flatnonzero(select)
    f = _road_frame(grid, hits, idx, ("curb_offset", "shoulder_edge", "lanes", "lane_width", "median", "markings"))
    edge_u = np.where(f.curbs, f.line_u["curb_offset"], f.line_u["shoulder_edge"])
    edge_v = np.where(f.curbs, f.line_v["curb_offset"], f.line_v["shoulder_edge"])
    off_road = (f.du > edge_u) & (f.dv > edge_v)
    in_junction = (f.du < f.line_u["curb_offset"] + 1.0) & (f.dv < f.line_v["curb_offset"] + 1.0)
    on_u = f.du < f.dv  # the road a hit lies on: the nearer line
    lateral = np.minimum(f.du, f.dv)
    along = np.where(on_u, f.v, f.u)
    line = {name: np.where(on_u, f.line_u[name], f.line_v[name]) for name in ("lanes", "lane_width", "median", "markings")}
    median, lanes, lane_w = line["median"], line["lanes"], line["lane_width"]
    highway = median > 0
    dash = np.where(highway, _dashed(along, HIGHWAY_DASH), _dashed(along, DASH))
    paint = (median == 0) & (lateral < MARKING_HALF_WIDTH) & dash  # centre line
    paint |= highway & (np.abs(lateral - (median / 2 - 0.2)) < MARKING_HALF_WIDTH)  # inner edge line
    for k in (1, 2):
        paint |= (lanes > k) & (np.abs(lateral - (median / 2 + k * lane_w)) < MARKING_HALF_WIDTH) & dash
    edge_line = (lanes > 1) | highway
    paint |= edge_line & (np.abs(lateral - (median / 2 + lanes * lane_w + 0.15)) < MARKING_HALF_WIDTH + 0.03)
    paint &= line["markings"] & ~in_junction & ~off_road

    patch = hash_uniform(grid.seed, grid.sequence, Stream.SWEEP, 7, np.floor(f.u / 1.5), np.floor(f.v / 1.5))
    material = np.full(len(idx), Material.ASPHALT, dtype=np.uint8)
    material[paint] = Material.MARKING
    material[off_road] = Material.GRASS
    hits.material[idx] = material
    hits.albedo[idx] = np.select([paint, off_road], [albedo(Material.MARKING, patch), albedo(Material.GRASS, patch)],
                                 albedo(Material.ASPHALT, 0.25 + 0.5 * patch))
    hits.label[idx] = LABEL[material]


def slab_texture(grid: RoadGrid, hits: Hits, select: np.ndarray) -> None:
    """Sidewalk paving within the sidewalk's width of the curb; lawn beyond it outside town centres."""
    if not select.any():
        return
    idx = np.flatnonzero(select)
    f = _road_frame(grid, hits, idx, ("curb_offset", "sidewalk"))
    depth_u, depth_v = f.du - f.line_u["curb_offset"], f.dv - f.line_v["curb_offset"]  # behind the curb
    walk = np.where(depth_u < depth_v, f.line_u["sidewalk"], f.line_v["sidewalk"])
    paved_district = np.array([d.buildings == "facades" for d in grid.districts])[f.district]
    lawn = (np.minimum(depth_u, depth_v) > walk) & ~paved_district
    patch = hash_uniform(grid.seed, grid.sequence, Stream.SWEEP, 8, np.floor(f.u), np.floor(f.v))
    hits.material[idx] = np.where(lawn, Material.GRASS, Material.PAVING).astype(np.uint8)
    hits.albedo[idx] = np.where(lawn, albedo(Material.GRASS, patch), albedo(Material.PAVING, patch))
    hits.label[idx] = np.where(lawn, Label.TERRAIN, Label.SIDEWALK)


def facade_texture(hits: Hits, select: np.ndarray) -> None:
    """Windows: glass in a floor-by-bay grid on facades."""
    w = hits.surface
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
