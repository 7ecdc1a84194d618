"""The interface every odometry method implements, and the registry the CLI chooses from.

A method sees the sweeps of a sequence in order and returns, for each sweep after the first, the
relative motion inv(T_{i-1}) T_i (4x4, LiDAR frame: it maps points of sweep i into sweep i-1).
It may keep state (the previous sweep's preprocessed cloud, a map, a cached network encoding).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import ConfigError, SelfVoxeLOError
from .timing import StageTimer

# KITTI's 10 Hz: the interval where a sequence's timestamps do not say (or do not increase).
NOMINAL_INTERVAL_S = 0.1


class RegistrationFailed(SelfVoxeLOError):
    """A method could not produce a motion for this frame; the pipeline falls back and logs why."""


class OdometryMethod:
    name: str = ""

    def settings(self) -> dict:
        """Every setting that changes the result, written to the results folder."""
        return {}

    def reset(self) -> None:
        """Forget every sweep seen so far (a new sequence begins)."""

    def counts(self) -> dict[str, int]:
        """How often the method's safeguards acted since the last reset (timing.json `counts`)."""
        return {}

    def register(
        self,
        points: np.ndarray,
        timer: StageTimer,
        prior: np.ndarray | None = None,
        interval_s: float = NOMINAL_INTERVAL_S,
    ) -> np.ndarray | None:
        """Take the next sweep (float32 [N, 4]); return its motion from the previous sweep, or None
        for the first sweep. `prior` is the pipeline's constant-velocity guess (the last accepted
        motion, carried on at its velocity over this interval), which a method may use as its
        initial guess; `interval_s` the seconds since the
        previous sweep (from the timestamps), for bounds that are rates. Raise RegistrationFailed
        when the sweep cannot be registered."""
        raise NotImplementedError

    def correct(self, motion: np.ndarray) -> None:
        """The pipeline replaced this frame's motion (a fallback); methods with internal state
        (a map, an absolute pose) re-anchor on it. Stateless methods ignore it."""


_REGISTRY: dict[str, Callable[..., OdometryMethod]] = {}


def register_method(name: str):
    def decorate(factory):
        _REGISTRY[name] = factory
        return factory

    return decorate


def available_methods() -> list[str]:
    from . import constant_velocity, kiss, mapping, network, scan_to_scan  # noqa: F401  (they register themselves)

    return list(_REGISTRY)


def make_method(name: str, **options) -> OdometryMethod:
    names = available_methods()
    if name not in _REGISTRY:
        raise ConfigError(f"unknown method {name!r}; available: {', '.join(names)}")
    return _REGISTRY[name](**options)
