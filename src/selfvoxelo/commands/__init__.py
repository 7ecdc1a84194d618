"""One module per CLI command; importing this package registers them all on `selfvoxelo.cli.app`,
in the order of the data flow (which is the order `--help` lists them in)."""

from . import simulate, info, show, train, checkpoint, odometry, benchmark, methods, evaluate, plot, ablate  # noqa: F401  isort: skip
