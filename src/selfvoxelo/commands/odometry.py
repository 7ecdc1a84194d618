"""The `odometry` command: one method on one sequence, written as a results folder."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import THREADS_HELP, app, default_threads
from ..odometry.method import LISTED

OPTION_HELP = "a method option KEY=VALUE (repeatable; `selfvoxelo methods` lists each method's)"
INIT_HELP = (
    "initial guess, identity or constant-velocity, of the methods that take one: icp-po2po, icp-po2pl, gicp and "
    "ndt (identity by default), loam and loam+mapping (constant-velocity by default)"
)
VERTICAL_HELP = "raise every point of a KITTI-layout sequence by DEG (0.205 for KITTI, as KISS-ICP reads it)"


@app.command()
def odometry(
    data: Path = typer.Option(..., "--data", help="KITTI root, Apollo root/sequence, sweep folder or bag"),
    out: Path = typer.Option(..., "--out", help="results folder"),
    method: str | None = typer.Option(
        None,
        "--method",
        help=", ".join(LISTED),
    ),
    sequence: str | None = typer.Option(None, "--sequence", help="sequence within a KITTI or Apollo root"),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="network checkpoint (net, net+mapping)"),
    frames: str | None = typer.Option(
        None, "--frames", help="run a slice A:B of the sequence; a step (0:1200:3, ::3) runs every third sweep"
    ),
    init: str | None = typer.Option(None, "--init", help=INIT_HELP),
    option: list[str] | None = typer.Option(None, "--option", help=OPTION_HELP),
    method_config: Path | None = typer.Option(
        None, "--method-config", help="YAML of method options, e.g. a results folder's config.yaml"
    ),
    topic: str | None = typer.Option(None, "--topic", help="PointCloud2 topic of a bag"),
    vertical_correction: float = typer.Option(0.0, "--vertical-correction", metavar="DEG", help=VERTICAL_HELP),
    threads: int | None = typer.Option(None, "--threads", min=1, help=THREADS_HELP),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda (network methods)"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace the results --out already holds"),
):
    """Run one odometry method on one sequence; write NN.txt, NN_tum.txt, timing.json, metrics.json, config.yaml."""
    from ..datasets import open_dataset
    from ..errors import ConfigError
    from ..evaluation import format_table
    from ..odometry import OdometryPipeline, Runtime, make_method, parse_frames, write_results
    from ..odometry.method import canonical_names, refuse_unused_device
    from ..odometry.method_config import chosen_options, read_method_config
    from ..output_folder import ODOMETRY, prepare_output
    from ..threads import choose_threads

    if method is None:
        named = list(read_method_config(method_config)) if method_config else []
        if len(named) != 1:
            raise ConfigError("--method: name the method (or give a --method-config that names exactly one)")
        method = named[0]
    (method,) = canonical_names([method])
    options = chosen_options([method], option, method_config, checkpoint=checkpoint, init=init)[method]
    policy = choose_threads(threads, default_threads())
    threads = policy.threads
    runner = make_method(method, options, Runtime(threads=threads, device=device))  # its faults first
    refuse_unused_device(device, [runner])
    seq = open_dataset(data, sequence, topic=topic, vertical_correction_deg=vertical_correction)
    span = parse_frames(frames, len(seq), f"sequence {seq.name}" if seq.name else str(data))
    prepare_output(out, ODOMETRY, overwrite)  # every fault is found before a frame is run
    result = OdometryPipeline(seq, runner, span, progress=not quiet, thread_policy=policy).run()
    source = {"data": str(data)} | ({"vertical_correction_deg": vertical_correction} if vertical_correction else {})
    metrics = write_results(out, result, source, device=device, threads=threads)
    summary = result.timer.summary(device, threads)["ms_per_frame"]
    typer.echo(
        f"{method} on {seq.name}: {len(span)} frames, {summary['total']:.1f} ms/frame, "
        f"{len(result.fallbacks)} fallback(s) -> {out}"
    )
    if metrics is not None:
        typer.echo(format_table(metrics))
