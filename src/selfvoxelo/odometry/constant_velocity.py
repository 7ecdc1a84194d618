"""The zero-motion baseline, and the constant-velocity guess the back end starts from.

`zero-motion` stands still: every motion is the identity. It has no measurement, so it is the
floor every method must beat. `ConstantVelocity` repeats the pipeline's last motion; it is the
guess of `cv+mapping`, not a method on its own (alone it would never move either).
"""

from __future__ import annotations

import numpy as np

from ..geometry import se3_exp, se3_log
from .method import NOMINAL_INTERVAL_S, MethodOptions, OdometryMethod, Runtime, register_method
from .timing import StageTimer


def constant_velocity(motion: np.ndarray, ratio: float) -> np.ndarray:
    """The last motion carried on at the same velocity for `ratio` times its interval (its twist
    scaled), so that a sweep dropped or a lower rate does not halve the guess; the motion itself
    where the intervals agree."""
    if abs(ratio - 1.0) < 1e-6:
        return motion.copy()
    return se3_exp(se3_log(motion) * ratio)


class ConstantVelocity(OdometryMethod):
    name = "constant-velocity"
    follows_prior = True  # False: every motion the identity, whatever the pipeline's guess

    def __init__(self, options: MethodOptions | None = None, runtime: Runtime | None = None):
        super().__init__(options, runtime)
        self._seen = False

    def reset(self) -> None:
        self._seen = False

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        if not self._seen:
            self._seen = True
            return None
        return prior.copy() if prior is not None and self.follows_prior else np.eye(4)


@register_method("zero-motion", MethodOptions, "stands still: every motion the identity (the floor)")
class ZeroMotion(ConstantVelocity):
    name = "zero-motion"
    follows_prior = False
