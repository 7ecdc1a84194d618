"""Errors that reach the user as one clear line (the CLI prints them without a traceback)."""

from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger("selfvoxelo")


class SelfVoxeLOError(Exception):
    """Base class: its message is complete and meant for the user as it is."""


class DataError(SelfVoxeLOError):
    """A file or folder that cannot be read as asked; the message names the path and the fault."""

    def __init__(self, path: str | Path, fault: str):
        self.path = Path(path)
        self.fault = fault
        super().__init__(f"{path}: {fault}")

    def __reduce__(self):  # pickled from a DataLoader worker: rebuild from both parts, not the message
        return type(self), (self.path, self.fault)


class ConfigError(SelfVoxeLOError):
    """A configuration, checkpoint or option that does not fit."""
