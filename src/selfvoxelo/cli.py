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


THREADS_HELP = "CPU threads (default: every free core up to 8, fewer while other programs keep cores busy)"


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


# Options that take several values after one flag (`--sequences 00 01 02`), as the CLI contract
# writes them; click wants the flag repeated, so the words are regrouped before parsing.
MULTI_OPTIONS = ("--sequences", "--methods", "--train", "--test", "--epsilons", "--train-sequences", "--test-sequences")


def _expand_multi_options(argv: list[str]) -> list[str]:
    """Regroup `--sequences 00 01` as `--sequences 00 --sequences 01`. A list that runs to the end
    of the line gives its last word back to the command's positional argument where that is still
    missing (`simulate --sequences 00 01 OUT`)."""
    out: list[str] = []
    current, trailing = None, []
    for word in argv:
        if word in MULTI_OPTIONS:
            current = word
            continue
        if current and not word.startswith("-"):
            out += [current, word]
            trailing.append(word)
            continue
        current, trailing = None, []
        out.append(word)
    if current and len(trailing) > 1 and _missing_positionals(out) > 0:
        out = out[:-2] + [trailing[-1]]
    return out


def _missing_positionals(argv: list[str]) -> int:
    """How many required positional arguments the command in `argv` still lacks. The command tree
    is read by duck typing: newer typer releases vendor click, so `click` may not be importable."""
    from . import commands  # noqa: F401  (registers every command on `app`)

    command, words = typer.main.get_command(app), list(argv)
    while hasattr(command, "commands") and words and words[0] in command.commands:
        command = command.commands[words.pop(0)]
    if hasattr(command, "commands"):
        return 0
    params = command.params
    valued = {name for p in params if p.param_type_name == "option" and not p.is_flag for name in p.opts}
    needed = sum(1 for p in params if p.param_type_name == "argument" and p.required)
    given, skip = 0, False
    for word in words:
        if skip:
            skip = False
        elif word.startswith("-"):
            skip = word in valued
        else:
            given += 1
    return needed - given


if __name__ == "__main__":
    sys.exit(main())
