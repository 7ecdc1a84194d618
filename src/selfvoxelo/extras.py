"""Optional dependencies, installed as pyproject extras: a missing one is a one-line error naming
the `pip install` that fixes it."""

from __future__ import annotations

from importlib.util import find_spec

from .errors import SelfVoxeLOError


class MissingExtra(SelfVoxeLOError):
    """An optional dependency is not installed."""


def installed(module: str) -> bool:
    try:
        return find_spec(module) is not None
    except ImportError:  # a parent package missing, or a finder that hides the module
        return False


def require(module: str, extra: str, what: str) -> None:
    """Raise MissingExtra unless `module` imports; `what` names the feature that needs it."""
    if not installed(module):
        raise MissingExtra(f"{what} needs the {module} package: pip install 'selfvoxelo[{extra}]'")
