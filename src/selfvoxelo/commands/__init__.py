"""One module per CLI command; importing this package registers them all on `selfvoxelo.cli.app`."""

from . import benchmark, evaluate, info, odometry, show, simulate, train  # noqa: F401
