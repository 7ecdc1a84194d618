"""The `plot` command: several runs' trajectories of one sequence in one figure."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import app


@app.command()
def plot(
    runs: list[str] = typer.Argument(..., metavar="NAME=POSES...", help="a label and its KITTI poses file, each"),
    data: Path = typer.Option(..., "--data", help="dataset root holding the sequence (and its ground truth)"),
    sequence: str | None = typer.Option(None, "--sequence", help="sequence within a KITTI or Apollo root"),
    out: Path = typer.Option(..., "--out", help="PNG to write"),
):
    """Draw runs of one sequence over its ground truth in one top view (LiDAR frame): for methods run
    by different commands (each run's NN.txt, KITTI format, camera frame)."""
    from ..datasets import open_dataset
    from ..errors import ConfigError
    from ..evaluation.plots import LIDAR_PLANE, plot_trajectories
    from ..output_folder import writable_file

    writable_file(out)
    seq = open_dataset(data, sequence)
    estimates = {}
    for run in runs:
        name, sep, path = run.partition("=")
        if not sep or not name or not path:
            raise ConfigError(f"{run}: expected NAME=POSES (a label, then a KITTI poses file)")
        estimates[name] = seq.read_estimate(path)
    title = f"sequence {seq.name} (LiDAR frame, top view)"
    plot_trajectories(out, seq.poses, estimates, title=title, plane=LIDAR_PLANE)
    typer.echo(f"wrote {out}")
