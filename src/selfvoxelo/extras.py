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


def require(module: str, extra: str, what: str, how: str | None = None) -> None:
    """Raise MissingExtra unless `module` imports; `what` names the feature that needs it, `how`
    the install where it is not an extra."""
    if not installed(module):
        how = how or f"pip install 'selfvoxelo[{extra}]'"
        raise MissingExtra(f"{what} needs the {module} package: {how}")
