"""The `show` command."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import app
from ..errors import ConfigError


@app.command()
def show(
    path: Path = typer.Argument(
        ..., help="a dataset root, sequence folder, sweep folder or bag (anything `info` reads)"
    ),
    sequence: str | None = typer.Option(None, "--sequence", help="sequence within a KITTI or Apollo root"),
    frame: int = typer.Option(0, "--frame", help="index of the sweep to draw"),
    color: str = typer.Option("height", "--color", help="height or reflectance"),
    out: Path | None = typer.Option(None, "--out", help="PNG to write (default: show_<sequence>_<frame>.png here)"),
    extent: float = typer.Option(50.0, "--extent", metavar="M", help="half-width of the picture in metres"),
    topic: str | None = typer.Option(None, "--topic", help="PointCloud2 topic of a bag"),
):
    """Draw one sweep from above, coloured by height or reflectance, with its ground-truth trajectory."""
    from ..datasets import open_dataset
    from ..evaluation.birdseye import COLOURINGS, Panel, render
    from ..geometry import inverse_pose
    from ..output_folder import writable_file

    if color not in COLOURINGS:
        raise ConfigError(f"--color: unknown colouring '{color}' (choose from {', '.join(COLOURINGS)})")
    if not extent > 0:
        raise ConfigError(f"--extent: must be positive, got {extent}")
    seq = open_dataset(path, sequence, topic=topic)
    if not 0 <= frame < len(seq):
        raise ConfigError(f"--frame: {frame} is out of range; {seq.name or path} has {len(seq)} sweeps")
    trajectory = None
    if seq.poses is not None:
        trajectory = inverse_pose(seq.poses[frame]) @ seq.poses  # the whole drive in this sweep's frame
    name = seq.name or Path(path).name
    out = writable_file(out or Path(f"show_{name}_{frame:06d}.png"))
    points = seq[frame]
    render(
        out, [Panel(points, f"{name} sweep {frame}: {len(points)} points", trajectory)], colour_by=color, extent=extent
    )
    typer.echo(f"wrote {out}")
