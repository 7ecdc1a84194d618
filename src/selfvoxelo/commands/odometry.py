"""The `odometry` command: one method on one sequence, written as a results folder."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import app, default_threads


@app.command()
def odometry(
    data: Path = typer.Option(..., "--data", help="KITTI root, Apollo root/sequence, sweep folder or bag"),
    method: str = typer.Option(
        ..., "--method", help="net, net+mapping, cv+mapping, icp-po2po, icp-po2pl, gicp, kiss-icp, constant-velocity"
    ),
    out: Path = typer.Option(..., "--out", help="results folder"),
    sequence: str | None = typer.Option(None, "--sequence", help="sequence within a KITTI or Apollo root"),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="network checkpoint (net, net+mapping)"),
    frames: str | None = typer.Option(
        None,
        "--frames",
        help="run a slice A:B of the sequence; a step (0:1200:3, ::3) runs every third sweep, as at a lower rate",
    ),
    init: str = typer.Option(
        "identity", "--init", help="initial guess of icp-po2po / icp-po2pl / gicp: identity or constant-velocity"
    ),
    topic: str | None = typer.Option(None, "--topic", help="PointCloud2 topic of a bag"),
    threads: int = typer.Option(default_threads(), "--threads", help="CPU threads"),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda (network methods)"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
):
    """Run one odometry method on one sequence; write NN.txt, NN_tum.txt, timing.json, metrics.json."""
    import torch

    from ..datasets import open_dataset
    from ..evaluation import format_table
    from ..odometry import OdometryPipeline, make_method, parse_frames, write_results

    torch.set_num_threads(threads)
    seq = open_dataset(data, sequence, topic=topic)
    span = parse_frames(frames, len(seq))
    runner = make_method(method, init=init, threads=threads, checkpoint=checkpoint, device=device)
    result = OdometryPipeline(seq, runner, span, progress=not quiet).run()
    metrics = write_results(out, result, {"data": str(data)}, device=device, threads=threads)
    summary = result.timer.summary(device, threads)["ms_per_frame"]
    typer.echo(
        f"{method} on {seq.name}: {len(span)} frames, {summary['total']:.1f} ms/frame, "
        f"{len(result.fallbacks)} fallback(s) -> {out}"
    )
    if metrics is not None:
        typer.echo(format_table(metrics))
