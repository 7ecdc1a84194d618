"""The `benchmark` command: every method on every sequence, the paper's Table 1 and runtime table."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import app, default_threads, split_values


@app.command()
def benchmark(
    data: Path = typer.Option(..., "--data", help="KITTI-layout root (or any layout `odometry` reads)"),
    sequences: list[str] | None = typer.Option(
        None, "--sequences", help="sequences to run (default: all under --data)"
    ),
    methods: list[str] | None = typer.Option(
        None, "--methods", help="methods to compare (default: every classic baseline)"
    ),
    out: Path = typer.Option(..., "--out", help="output folder: table.md, results.json, plots/, runs/"),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="network checkpoint (net, net+mapping)"),
    frames: str | None = typer.Option(
        None,
        "--frames",
        help="run a slice A:B of every sequence; a step (0:1200:3, ::3) runs every third sweep, as at a lower rate",
    ),
    init: str = typer.Option(
        "identity", "--init", help="initial guess of the ICP baselines: identity or constant-velocity"
    ),
    threads: int = typer.Option(default_threads(), "--threads", help="CPU threads"),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda (network methods)"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bars"),
):
    """Run several methods on several sequences; write table.md, results.json and plots."""
    import torch

    from ..datasets import list_sequences
    from ..odometry import make_method
    from ..odometry.benchmark import run_benchmark

    torch.set_num_threads(threads)
    names = split_values(sequences) or list_sequences(data) or [None]
    chosen = split_values(methods) or ["constant-velocity", "icp-po2po", "icp-po2pl", "gicp", "kiss-icp"]
    options = {"init": init, "threads": threads, "checkpoint": checkpoint, "device": device}
    for method in chosen:  # fail on a bad method name before hours of running
        make_method(method, **options)
    run_benchmark(data, names, chosen, out, options, frames=frames, device=device, threads=threads, progress=not quiet)
    typer.echo((out / "table.md").read_text())
