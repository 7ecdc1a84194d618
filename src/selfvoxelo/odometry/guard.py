"""Plausibility bounds on a frame's motion: a registration that moves further or turns faster than a
car can between two sweeps is treated as degenerate, and the pipeline falls back to constant
velocity. The bounds are rates, scaled by the time between the sweeps (their timestamps), so a
sequence recorded at 5 Hz, or one that dropped a sweep, is held to the same car."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..geometry import rotation_angle
from .method import NOMINAL_INTERVAL_S


@dataclass
class MotionGuard:
    # 40 m/s is 144 km/h (4 m a sweep at 10 Hz); 100 deg/s (10 deg a sweep) is a hairpin at speed.
    max_speed_mps: float = 40.0
    max_turn_rate_dps: float = 100.0

    def check(self, motion: np.ndarray, interval_s: float = NOMINAL_INTERVAL_S) -> str | None:
        """None when the motion is plausible over `interval_s` seconds, else the reason it is not."""
        if not np.all(np.isfinite(motion)):
            return "motion holds NaN or inf"
        step = float(np.linalg.norm(motion[:3, 3]))
        turn = float(np.degrees(rotation_angle(motion[:3, :3])))
        if step > self.max_speed_mps * interval_s:
            return f"jump of {step:.2f} m in {interval_s:.2f} s exceeds {self.max_speed_mps * interval_s:.1f} m"
        if turn > self.max_turn_rate_dps * interval_s:
            return f"turn of {turn:.1f} deg in {interval_s:.2f} s exceeds {self.max_turn_rate_dps * interval_s:.1f} deg"
        return None

    def settings(self) -> dict:
        return asdict(self)
