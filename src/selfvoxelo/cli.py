"""The `selfvoxelo` command line: thin wrappers that parse options and call the library.

Errors meant for the user (SelfVoxeLOError) print as one line and exit with status 2; anything else
is a bug and keeps its traceback.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import List, Optional

import typer

from .errors import SelfVoxeLOError

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, no_args_is_help=True,
                  help="Self-supervised LiDAR odometry with voxel-based sparse 3D networks.")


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


@app.command()
def evaluate(
    gt_dir: Path = typer.Option(..., "--gt-dir", help="ground-truth poses folder (NN.txt, KITTI format)"),
    est_dir: Path = typer.Option(..., "--est-dir", help="estimated trajectories (NN.txt, KITTI format)"),
    sequences: Optional[List[str]] = typer.Option(None, "--sequences", help="sequences to score (default: every NN.txt in --est-dir with a ground truth)"),
    json_path: Optional[Path] = typer.Option(None, "--json", help="write the metrics JSON here"),
    plots: Optional[Path] = typer.Option(None, "--plots", help="write trajectory and error-by-length PNGs into this folder"),
):
    """Score trajectories with the KITTI odometry metric, exactly as the official devkit."""
    from . import atomic
    from .evaluation import format_table, metrics_json, score_directories
    from .evaluation.plots import plot_errors_by_length, plot_trajectories

    scores = score_directories(gt_dir, est_dir, _split(sequences))
    metrics = metrics_json(scores)
    typer.echo(format_table(metrics))
    typer.echo("t_rel, r_rel: devkit mean over 100-800 m segments; ATE after SE(3) alignment; RPE per frame")
    if json_path:
        atomic.write_json(json_path, metrics)
    if plots:
        for s in scores:
            plot_trajectories(plots / f"{s.name}_trajectory.png", s.gt, {est_dir.name: s.est}, title=f"sequence {s.name}")
            plot_errors_by_length(plots / f"{s.name}_errors_by_length.png", {est_dir.name: s.segments.by_length()},
                                  title=f"sequence {s.name}")


@app.command()
def info(
    path: Path = typer.Argument(..., help="a dataset root, sequence folder, sweep folder or bag"),
    sequence: Optional[str] = typer.Option(None, "--sequence", help="sequence within a KITTI or Apollo root"),
    topic: Optional[str] = typer.Option(None, "--topic", help="PointCloud2 topic of a bag"),
):
    """Say what layout a path holds: its sequences, sweeps, points per sweep and ground truth."""
    import numpy as np

    from .datasets import list_sequences, open_dataset

    names = [sequence] if sequence else (list_sequences(path) or [None])
    for name in names:
        seq = open_dataset(path, name, topic=topic)
        first = seq[0]
        travelled = ""
        if seq.poses is not None:
            length = np.linalg.norm(np.diff(seq.poses[:, :3, 3], axis=0), axis=1).sum()
            travelled = f", path {length:.1f} m"
        typer.echo(f"{type(seq).__name__:>16} {seq.name:>10}: {len(seq):6d} sweeps, {len(first):7d} points in the first, "
                   f"ground truth: {'yes' if seq.poses is not None else 'no'}{travelled}")


def _split(values: Optional[List[str]]) -> Optional[List[str]]:
    """Accept `--sequences 00 01` (typer gives one per flag) as well as `--sequences 00,01`."""
    if not values:
        return None
    return [v for item in values for v in item.replace(",", " ").split()]


def main(argv: list[str] | None = None) -> int:
    _setup_logging()
    argv = _expand_multi_options(list(sys.argv[1:] if argv is None else argv))
    try:
        app(args=argv, prog_name="selfvoxelo", standalone_mode=False)
    except SelfVoxeLOError as exc:
        typer.echo(f"error: {exc}", err=True)
        return 2
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        return 130
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        typer.echo("aborted", err=True)
        return 1
    except Exception as exc:  # click usage errors come as ClickException
        import click

        if isinstance(exc, click.ClickException):
            exc.show()
            return exc.exit_code
        raise
    return 0


# Options that take several values after one flag (`--sequences 00 01 02`), as DESIGN.md's contract
# writes them; click wants the flag repeated, so the words are regrouped before parsing.
MULTI_OPTIONS = ("--sequences", "--methods", "--train", "--test")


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
