"""From ray hits to measured returns: windows, detection, range noise and reflectance.

- Windows: facade hits inside a window of the floor-by-bay pattern become glass (every other
  surface has its final material in the mesh).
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

from .materials import RESPONSE, Material, Response
from .sensor import SensorConfig

GAMMA = 0.5  # incidence exponent of the received power
POWER_THRESHOLD = 4.0e-5  # albedo / m^2 at 50 % detection (10 % at 50 m, 80 % at ~140 m)
THRESHOLD_WIDTH = 0.6  # softness of the threshold, in log-power
GRAZING_COS = 0.02
GLASS_SEEN = 0.6  # share of glass hits that return, from the glass or from just behind it
PENETRATION = {Material.FOLIAGE: 0.12, Material.GRASS: 0.02, Material.GLASS: 0.3}  # mean depth (m)
DIMMING = (20.0, 60.0, 0.3)  # reflectance falls linearly from 1x at 20 m to 0.3x at 80 m


@dataclass
class Hits:
    """What the return model needs about the rays that hit a surface."""

    distance: np.ndarray  # metres along the beam
    cos_incidence: np.ndarray
    material: np.ndarray  # uint8
    albedo: np.ndarray  # float32
    label: np.ndarray  # uint16
    instance: np.ndarray  # uint16
    facade: np.ndarray  # indices of the hits on facades
    facade_point: np.ndarray  # [len(facade), 3] world: where they hit
    windows: np.ndarray  # [len(facade), 6] float32: their window patterns (see primitives.MeshPart)


def window_texture(hits: Hits) -> None:
    """Windows: glass in a floor-by-bay grid on facades."""
    patterned = hits.windows[:, 4] > 0
    idx = hits.facade[patterned]
    if len(idx) == 0:
        return
    w = hits.windows[patterned].astype(np.float64)
    p = hits.facade_point[patterned]
    along = p[:, 0] * w[:, 0] + p[:, 1] * w[:, 1] - w[:, 2]
    height = p[:, 2] - w[:, 3]
    in_floor = np.mod(height, w[:, 4])
    in_bay = np.mod(along, w[:, 5]) / w[:, 5]
    glass = (height > 0.6) & (in_floor > 1.0) & (in_floor < 2.2) & (in_bay > 0.25) & (in_bay < 0.75) & (along > 1.0)
    hits.material[idx[glass]] = Material.GLASS
    hits.albedo[idx[glass]] = 0.06


def measure(hits: Hits, config: SensorConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which hits return (mask), their measured range and reflectance."""
    n = len(hits.distance)
    response = RESPONSE[hits.material]
    cos = np.clip(hits.cos_incidence, 0.0, 1.0).astype(np.float32)
    r = np.maximum(hits.distance, 1.0).astype(np.float32)
    power = hits.albedo * np.sqrt(cos) / (r * r) if GAMMA == 0.5 else hits.albedo * cos**GAMMA / (r * r)
    score = (np.log(np.maximum(power, 1e-30)) - np.float32(np.log(POWER_THRESHOLD))) / np.float32(THRESHOLD_WIDTH)
    p_detect = 1.0 / (1.0 + np.exp(-np.clip(score, -50, 50)))
    p_detect[response == Response.RETROREFLECTIVE] = np.maximum(p_detect[response == Response.RETROREFLECTIVE], 0.98)
    p_detect[response == Response.GLASS] *= GLASS_SEEN
    p_detect *= 1.0 - config.random_dropout
    p_detect[cos < GRAZING_COS] = 0.0
    seen = rng.random(n, dtype=np.float32) < p_detect
    seen &= (hits.distance <= config.max_range) & (hits.distance >= config.min_range)

    measured = hits.distance + config.range_noise * rng.standard_normal(n, dtype=np.float32)
    for material, depth in PENETRATION.items():
        m = np.flatnonzero(hits.material == material)
        measured[m] += rng.exponential(depth, len(m))

    shade = np.where(response == Response.RETROREFLECTIVE, 0.9 + 0.1 * cos, 0.75 + 0.25 * cos)
    start, span, floor = DIMMING
    dimming = np.clip(1.0 - (1.0 - floor) * (r - start) / span, floor, 1.0)
    reflectance = hits.albedo * shade * dimming * np.exp(np.float32(0.15) * rng.standard_normal(n, dtype=np.float32))
    reflectance = np.clip(np.round(reflectance, 2), 0.0, 0.99)
    return seen, measured, reflectance
