"""The shipped models, as package data: found in a checkout and in an installed wheel alike
(docs/model_zoo.md says how each was trained and what it scores)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import ConfigError

SHIPPED_MODEL = "selfvoxelo-small-sim.pt"


def shipped_model() -> Path:
    """The path of the default model of `--method net`."""
    path = Path(str(resources.files(__name__).joinpath(SHIPPED_MODEL)))
    if not path.is_file():
        raise ConfigError(f"the shipped model {SHIPPED_MODEL} is missing from this install ({path}); pass --checkpoint")
    return path
