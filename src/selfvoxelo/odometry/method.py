"""The interface every odometry method implements, its typed options, and the registry the CLI
chooses from.

A method sees the sweeps of a sequence in order and returns, for each sweep after the first, the
relative motion inv(T_{i-1}) T_i (4x4, LiDAR frame: it maps points of sweep i into sweep i-1).
It may keep state (the previous sweep's preprocessed cloud, a map, a cached network encoding).
Each method declares a pydantic model of its options (`MethodOptions`): an unknown key or a bad
value is a one-line error naming the method and the key. Threads and device are not options: they
change how fast a method runs, not what it finds (`Runtime`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..errors import ConfigError, SelfVoxeLOError, log
from .timing import StageTimer

# KITTI's 10 Hz: the interval where a sequence's timestamps do not say (or do not increase).
NOMINAL_INTERVAL_S = 0.1


class RegistrationFailed(SelfVoxeLOError):
    """A method could not produce a motion for this frame; the pipeline falls back and logs why."""


class SweepUnusable(RegistrationFailed):
    """The sweep itself is unusable (too few points): the method raised before changing its state,
    so the next sweep registers against the last usable one and the pipeline counts one fallback."""


# Where a scan-to-scan registration starts: the identity (the paper's two-frame protocol) or the
# pipeline's constant-velocity guess (the last motion).
InitialGuess = Literal["identity", "constant-velocity"]


def initial_guess(init: InitialGuess, prior: np.ndarray | None) -> np.ndarray:
    """The start a method's `init` option asks for (the identity where there is no prior yet)."""
    return prior.copy() if init == "constant-velocity" and prior is not None else np.eye(4)


class MethodOptions(BaseModel):
    """Every setting of a method that changes its result; a method without settings has none."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class DeskewOptions(MethodOptions):
    """The options of a method that deskews raw sweeps (deskew.py)."""

    deskew: bool = Field(
        True,
        description="deskew raw sweeps with the last motion, at constant velocity over the revolution "
        "(sweeps that are already motion-compensated, as KITTI's, are left as they are)",
    )


@dataclass(frozen=True)
class Runtime:
    threads: int = 2
    device: str = "cpu"


class OdometryMethod:
    name: str = ""
    deskews_itself: bool = False  # True: given raw sweeps, the method deskews them (`times` in register)
    uses_device: bool = False  # True: `Runtime.device` (a GPU) runs part of the method

    def __init__(self, options: MethodOptions | None = None, runtime: Runtime | None = None):
        self.options = options if options is not None else MethodOptions()
        self.runtime = runtime or Runtime()

    def settings(self) -> dict:
        """What the results folder's config.yaml records beside the options: libraries and the like."""
        return {}

    def resolved_options(self) -> dict:
        """The options as run, every default filled in: `--method-config` with them repeats the run."""
        return self.options.model_dump(mode="json")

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
        times: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """Take the next sweep (float32 [N, 4]); return its motion from the previous sweep, or None
        for the first sweep. `prior` is the pipeline's constant-velocity guess (the last accepted
        motion, carried on at its velocity over this interval), which a method may start from;
        `interval_s` the seconds since the previous sweep, for bounds that are rates. `times`
        (seconds from the sweep's reference time) come only to a method that `deskews_itself`,
        for a raw sweep. Raise RegistrationFailed when the sweep cannot be registered."""
        raise NotImplementedError

    def wants_deskewing(self) -> bool:
        return bool(getattr(self.options, "deskew", False))

    def correct(self, motion: np.ndarray) -> None:
        """The pipeline replaced this frame's motion (a fallback); methods with internal state
        (a map, an absolute pose) re-anchor on it. Stateless methods ignore it."""


@dataclass(frozen=True)
class MethodSpec:
    factory: Callable[[MethodOptions, Runtime], OdometryMethod]
    options: type[MethodOptions]
    summary: str


_REGISTRY: dict[str, MethodSpec] = {}
# The order in which the CLI and the docs list the methods (whatever order they registered in).
LISTED = (
    "net",
    "net+mapping",
    "cv+mapping",
    "icp-po2po",
    "icp-po2pl",
    "gicp",
    "kiss-icp",
    "genz-icp",
    "ndt",
    "loam",
    "loam+mapping",
    "zero-motion",
)
# Published names stay accepted: an old name runs the method under its new one, with a note.
ALIASES = {"constant-velocity": "zero-motion"}


def register_method(name: str, options: type[MethodOptions], summary: str):
    """Register a factory (a class or a function of (options, runtime)) under `name`."""

    def decorate(factory):
        _REGISTRY[name] = MethodSpec(factory, options, summary)
        return factory

    return decorate


def _load_all() -> None:
    from . import constant_velocity, genz, kiss, loam, mad, mapping, ndt, network, scan_to_scan  # noqa: F401  (they register themselves)


def available_methods() -> list[str]:
    _load_all()
    return sorted(_REGISTRY, key=lambda name: (LISTED.index(name) if name in LISTED else len(LISTED), name))


def method_spec(name: str) -> MethodSpec:
    names = available_methods()
    name = ALIASES.get(name, name)
    if name not in _REGISTRY:
        raise ConfigError(f"unknown method {name!r}; available: {', '.join(names)}")
    return _REGISTRY[name]


def canonical_names(names: list[str]) -> list[str]:
    """`names` with each old name replaced by the method's name now (a note says so)."""
    for name in names:
        if name in ALIASES:
            log.info("method %s is named %s now (it stands still: no measurement moves it)", name, ALIASES[name])
    return [ALIASES.get(name, name) for name in names]


def method_options(name: str, values: dict | MethodOptions | None = None) -> MethodOptions:
    """`values` validated as method `name`'s options (or one line naming the method and the key)."""
    spec = method_spec(name)
    if isinstance(values, spec.options):
        return values
    try:
        return spec.options.model_validate(dict(values or {}))
    except ValidationError as error:
        first = error.errors()[0]
        key = ".".join(str(part) for part in first["loc"]) or "(options)"
        if first["type"] == "extra_forbidden":
            known = ", ".join(spec.options.model_fields) or "none"
            raise ConfigError(f"method {name}: unknown option {key!r} (its options: {known})") from None
        raise ConfigError(f"method {name}: option {key}: {first['msg']}") from None


def refuse_unused_device(device: str, methods: list[OdometryMethod]) -> None:
    """`--device` other than the CPU for methods that never use it is an error, not a CPU run."""
    if device != "cpu" and not any(m.uses_device for m in methods):
        names = ", ".join(m.name for m in methods)
        raise ConfigError(f"--device {device}: {names} run(s) on the CPU only; a GPU serves net and net+mapping")


def make_method(name: str, options: dict | MethodOptions | None = None, runtime: Runtime | None = None):
    """Method `name` with these options (the rest at their defaults)."""
    spec = method_spec(name)
    return spec.factory(method_options(name, options), runtime or Runtime())
