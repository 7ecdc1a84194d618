"""The Velodyne HDL-64E: beam angles, firing directions and times, and the ego car's shadow.

64 lasers in two blocks: the upper 32 from +2.0 deg down to -8.33 deg (1/3 deg apart), the lower
32 from -8.83 deg to -24.8 deg (about 1/2 deg apart), 1.73 m above the ground as on KITTI's car.
The head spins clockwise seen from above at 10 Hz and fires a column of 64 beams every
`azimuth_step_deg`; each sweep starts at a random phase within one step (the spin is not
synchronised with the frame clock). Directions come ordered as KITTI's `.bin` files are: by laser
from the top beam down, and within a laser by azimuth atan2(y, x) increasing from 0 (straight
ahead) through 360 deg. The reference time of a sweep is when the beams face forward (KITTI
triggers its cameras then), so a column at azimuth `a` (counter-clockwise, in (-180, 180]) fires
`-a / 360` of a rotation period from it: the sweep spans [-0.05, +0.05] s at 10 Hz.

The roof and bonnet of the car hide the lowest beams straight ahead and behind; the hidden
sectors are those measured on KITTI sweeps (no return there, as in KITTI's files).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

UPPER_BLOCK_DEG = np.linspace(2.0, -8.33, 32)
LOWER_BLOCK_DEG = np.linspace(-8.83, -24.8, 32)
ELEVATIONS_DEG = np.concatenate([UPPER_BLOCK_DEG, LOWER_BLOCK_DEG])
# half-width (deg) of the sector hidden by the car body, by beam depression (deg), fitted to KITTI 00/07
REAR_SHADOW = ([19.0, 19.13, 19.65, 24.8], [0.0, 12.0, 22.0, 34.0])
FRONT_SHADOW = ([21.5, 21.7, 24.8], [0.0, 11.0, 20.5])


@dataclass(frozen=True)
class SensorConfig:
    azimuth_step_deg: float = 0.172  # 2093 columns, as KITTI's lower lasers show: ~134k beams, ~120k returns in town
    range_noise: float = 0.02  # metres, sigma along the beam
    max_range: float = 120.0
    min_range: float = 0.9
    mount_height: float = 1.73
    rotation_hz: float = 10.0
    random_dropout: float = 0.01  # share of returns lost at random
    rolling: bool = False  # keep each column's own time and pose (no motion compensation)

    @property
    def columns(self) -> int:
        return int(round(360.0 / self.azimuth_step_deg))

    @property
    def period(self) -> float:
        return 1.0 / self.rotation_hz


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Into (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a), 2 * np.pi)


class Hdl64:
    def __init__(self, config: SensorConfig):
        self.config = config
        self.elevations = np.radians(ELEVATIONS_DEG)
        self.lasers = len(self.elevations)
        self.columns = config.columns
        self.step = 2 * np.pi / self.columns
        base = np.arange(self.columns) * self.step
        depression = -ELEVATIONS_DEG[:, None]
        behind = np.degrees(np.abs(wrap_angle(base - np.pi)))[None, :]
        ahead = np.degrees(np.abs(wrap_angle(base)))[None, :]
        rear = np.interp(depression, *REAR_SHADOW, left=0.0)
        front = np.interp(depression, *FRONT_SHADOW, left=0.0)
        self.body_shadow = (behind < rear) | (ahead < front)  # [lasers, columns]
        # the beams that leave the car, laser-major then by azimuth: KITTI's order
        self.live_lasers, self.live_columns = np.nonzero(~self.body_shadow)
        self._live_cos = np.cos(self.elevations)[self.live_lasers]
        self._live_sin = np.sin(self.elevations)[self.live_lasers]

    def azimuths(self, phase: float) -> np.ndarray:
        """Column azimuths (counter-clockwise from straight ahead) for a sweep starting at `phase` in [0, 1)."""
        return (np.arange(self.columns) + phase) * self.step

    def directions(self, azimuths: np.ndarray) -> np.ndarray:
        """Unit directions of the live beams (`live_lasers`, `live_columns`) in the sensor frame, [n, 3]."""
        ca, sa = np.cos(azimuths)[self.live_columns], np.sin(azimuths)[self.live_columns]
        return np.stack([self._live_cos * ca, self._live_cos * sa, self._live_sin], axis=-1)

    def firing_offsets(self, azimuths: np.ndarray) -> np.ndarray:
        """Time of each column relative to the sweep's reference time (the head spins clockwise)."""
        return -wrap_angle(azimuths) / (2 * np.pi) * self.config.period
