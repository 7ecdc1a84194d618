"""A constant-velocity Kalman filter of the car's translation, fed by gated measurements of it.

The back end uses it where the map cannot tell two fits apart: along a road with nothing beside
it, a fit stays where it starts, so the fit from the last motion keeps the last motion however
the car's speed changes. Fed by the network's readings alone (a fit there only echoes its start),
the filter carries the speed, and the fit nearer to it wins the tie.
"""

from __future__ import annotations

import numpy as np


class StepFilter:
    """The velocity (m/s, in the previous sweep's frame) with one isotropic variance.

    Between frames the velocity may change by `acceleration_mps2` times the interval (one sigma).
    A measurement further from the estimate than `gate_sigma` of their joint sigma is refused:
    a reading that far off is a failure, not news. After `restart_after` refusals in a row the
    estimate is the failure, and the filter starts again from the next measurement.
    """

    def __init__(self, acceleration_mps2: float, gate_sigma: float = 3.0, restart_after: int = 3):
        self.acceleration_mps2 = acceleration_mps2
        self.gate_sigma = gate_sigma
        self.restart_after = restart_after
        self.reset()

    def reset(self) -> None:
        self.velocity: np.ndarray | None = None  # none until the first measurement
        self.variance = 0.0  # of each component, (m/s)^2
        self.refused = 0  # measurements refused in a row

    def predict(self, interval_s: float) -> None:
        if self.velocity is not None:
            self.variance += (self.acceleration_mps2 * interval_s) ** 2

    def step(self, interval_s: float) -> np.ndarray | None:
        """The translation expected over `interval_s`, or None before any measurement."""
        return None if self.velocity is None else self.velocity * interval_s

    def admits(self, translation: np.ndarray, interval_s: float, error_m: float) -> bool:
        """Whether the gate would let in this translation as a measurement (any, before the first)."""
        if self.velocity is None:
            return True
        velocity = np.asarray(translation, dtype=float) / interval_s
        joint = self.variance + (error_m / interval_s) ** 2
        return bool(np.linalg.norm(velocity - self.velocity) <= self.gate_sigma * np.sqrt(joint))

    def measure(self, translation: np.ndarray, interval_s: float, error_m: float) -> bool:
        """Fuses a translation read over `interval_s` whose error is `error_m` (one sigma); False
        where the gate refused it."""
        velocity = np.asarray(translation, dtype=float) / interval_s
        noise = (error_m / interval_s) ** 2
        if self.velocity is None or self.refused >= self.restart_after:
            self.velocity, self.variance, self.refused = velocity, noise, 0
            return True
        if not self.admits(translation, interval_s, error_m):
            self.refused += 1
            return False
        self.refused = 0
        joint = self.variance + noise
        gain = self.variance / joint
        self.velocity = self.velocity + gain * (velocity - self.velocity)
        self.variance = (1.0 - gain) * self.variance
        return True
