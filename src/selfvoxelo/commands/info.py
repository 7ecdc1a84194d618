"""The `info` command."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import app


@app.command()
def info(
    path: Path = typer.Argument(..., help="a dataset root, sequence folder, sweep folder or bag"),
    sequence: str | None = typer.Option(None, "--sequence", help="sequence within a KITTI or Apollo root"),
    topic: str | None = typer.Option(None, "--topic", help="PointCloud2 topic of a bag"),
):
    """Say what layout a path holds: its sequences, sweeps, points per sweep and ground truth."""
    import numpy as np

    from ..datasets import list_sequences, open_dataset

    names = [sequence] if sequence else (list_sequences(path) or [None])
    for name in names:
        seq = open_dataset(path, name, topic=topic)
        first = seq[0]
        travelled = ""
        if seq.poses is not None:
            length = np.linalg.norm(np.diff(seq.poses[:, :3, 3], axis=0), axis=1).sum()
            travelled = f", path {length:.1f} m"
        typer.echo(
            f"{type(seq).__name__:>16} {seq.name:>10}: {len(seq):6d} sweeps, {len(first):7d} points in the first, "
            f"ground truth: {'yes' if seq.poses is not None else 'no'}{travelled}"
        )
