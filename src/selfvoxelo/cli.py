"""The `selfvoxelo` command line: thin wrappers that parse options and call the library.

Errors meant for the user (SelfVoxeLOError) print as one line and exit with status 2; anything else
is a bug and keeps its traceback.
"""

from __future__ import annotations

import logging
import os
import sys

import typer

from .errors import SelfVoxeLOError

app = typer.Typer(
    add_completion=False,
    pretty_exceptions_enable=False,
    no_args_is_help=True,
    help="Self-supervised LiDAR odometry with voxel-based sparse 3D networks.",
)


class _OneLine(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"{record.levelname.lower()}: {record.getMessage()}"


def _setup_logging() -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_OneLine())
    logger = logging.getLogger("selfvoxelo")
    logger.handlers[:] = [handler]
    logger.setLevel(logging.INFO)
    logger.propagate = False


def default_threads() -> int:
    """The CPU threads a command uses unless told: every core, up to 8."""
    return max(1, min(os.cpu_count() or 1, 8))


def split_values(values: list[str] | None) -> list[str] | None:
    """Accept `--sequences 00 01` (typer gives one per flag) as well as `--sequences 00,01`."""
    if not values:
        return None
    return [v for item in values for v in item.replace(",", " ").split()]


def main(argv: list[str] | None = None) -> int:
    from . import commands  # noqa: F401  (registers every command on `app`)

    _setup_logging()
    argv = _expand_multi_options(list(sys.argv[1:] if argv is None else argv))
    try:
        app(args=argv, prog_name="selfvoxelo")  # standalone: usage errors print and exit by themselves
    except SelfVoxeLOError as exc:
        typer.echo(f"error: {exc}", err=True)
        return 2
    return 0


# Options that take several values after one flag (`--sequences 00 01 02`), as DESIGN.md's contract
# writes them; click wants the flag repeated, so the words are regrouped before parsing.
MULTI_OPTIONS = ("--sequences", "--methods", "--train", "--test", "--epsilons")


def _expand_multi_options(argv: list[str]) -> list[str]:
    out: list[str] = []
    current = None
    for word in argv:
        if word in MULTI_OPTIONS:
            current = word
            continue
        if current and not word.startswith("-"):
            out += [current, word]
            continue
        current = None
        out.append(word)
    return out


if __name__ == "__main__":
    sys.exit(main())
