"""Plausibility bounds on a frame's motion: a registration that jumps further than a car can in
one sweep is treated as degenerate, and the pipeline falls back to constant velocity."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..geometry import rotation_angle


@dataclass
class MotionGuard:
    # 4 m a frame is 144 km/h at 10 Hz; 10 deg a frame is a 100 deg/s turn.
    max_translation_m: float = 4.0
    max_rotation_deg: float = 10.0

    def check(self, motion: np.ndarray) -> str | None:
        """None when the motion is plausible, else the reason it is not."""
        if not np.all(np.isfinite(motion)):
            return "motion holds NaN or inf"
        step = float(np.linalg.norm(motion[:3, 3]))
        turn = float(np.degrees(rotation_angle(motion[:3, :3])))
        if step > self.max_translation_m:
            return f"jump of {step:.2f} m exceeds {self.max_translation_m} m"
        if turn > self.max_rotation_deg:
            return f"turn of {turn:.1f} deg exceeds {self.max_rotation_deg} deg"
        return None

    def settings(self) -> dict:
        return asdict(self)
