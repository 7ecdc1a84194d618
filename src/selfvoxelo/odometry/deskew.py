"""Motion compensation within a sweep: each point moved to where the sensor was at the sweep's
reference time, with a constant velocity over the revolution.

A spinning LiDAR fires its columns over one revolution (0.1 s at 10 Hz), so on a moving car a raw
sweep is skewed: at 10 m/s the last column fires 1 m from the first. The times come from each
point's azimuth, which KITTI-format `.bin` files allow: the head spins clockwise seen from above
and the reference time is when the beams face forward (KITTI triggers its cameras then), so a
point at azimuth `a` (counter-clockwise, in (-pi, pi]) was fired `-a / 2 pi` of a revolution from
it. The simulator's raw sweeps follow the same convention (simulation/sensor.py).
"""

from __future__ import annotations

import numpy as np

from ..geometry import se3_exp, se3_log

SWEEP_PERIOD_S = 0.1  # one revolution of a 10 Hz sensor (KITTI's HDL-64E)
TIME_BINS = 2048  # one pose per bin: at 30 m/s a bin spans under 1.5 mm of driving


def azimuth_times(points: np.ndarray, period_s: float = SWEEP_PERIOD_S) -> np.ndarray:
    """Each point's firing time (s) relative to the sweep's reference time, in [-period/2, period/2]."""
    azimuth = np.arctan2(points[:, 1], points[:, 0])
    return -azimuth / (2 * np.pi) * period_s


def deskew(
    points: np.ndarray,
    motion: np.ndarray,
    interval_s: float,
    period_s: float = SWEEP_PERIOD_S,
    times: np.ndarray | None = None,
) -> np.ndarray:
    """`points` (float32 [N, >=3]) moved into the sensor frame at the reference time, assuming the
    sensor moved by `motion` (4x4, inv(T_previous) T_this) over `interval_s` at constant velocity.
    Columns beyond xyz (reflectance) are kept. `times` default to `azimuth_times`."""
    twist = se3_log(np.asarray(motion, dtype=np.float64)) / float(interval_s)  # per second
    if not np.any(twist) or len(points) == 0:
        return points
    if times is None:
        times = azimuth_times(points, period_s)
    half = period_s / 2
    centres = (np.arange(TIME_BINS) + 0.5) * (period_s / TIME_BINS) - half
    bins = np.clip(((times + half) * (TIME_BINS / period_s)).astype(np.int64), 0, TIME_BINS - 1)
    poses = se3_exp(centres[:, None] * twist[None, :])  # [bins, 4, 4]: reference <- firing time
    rows = poses[:, :3, :].reshape(TIME_BINS, 12).astype(np.float32)[bins]  # each point's [R | t], row by row
    x, y, z = (points[:, i].astype(np.float32) for i in range(3))
    out = points.copy()
    for i in range(3):  # column by column, with no [N, 3, 3] array of rotations
        out[:, i] = rows[:, 4 * i] * x + rows[:, 4 * i + 1] * y + rows[:, 4 * i + 2] * z + rows[:, 4 * i + 3]
    return out
