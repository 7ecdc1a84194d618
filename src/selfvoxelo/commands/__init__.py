"""One module per CLI command; importing this package registers them all on `selfvoxelo.cli.app`."""

from . import evaluate, info  # noqa: F401
