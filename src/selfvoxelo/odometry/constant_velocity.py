"""Constant velocity: each motion repeats the last one, the first is the identity.

Alone it never moves (it has no measurement); it is the floor every method must beat and the
fallback the pipeline uses for a degenerate frame.
"""

from __future__ import annotations

import numpy as np

from .method import NOMINAL_INTERVAL_S, MethodOptions, OdometryMethod, Runtime, register_method
from .timing import StageTimer


@register_method("constant-velocity", MethodOptions, "repeats the last motion; alone it never moves (the floor)")
class ConstantVelocity(OdometryMethod):
    name = "constant-velocity"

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
        return np.eye(4) if prior is None else prior.copy()
