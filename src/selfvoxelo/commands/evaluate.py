"""The `evaluate` command."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import app, split_values


@app.command()
def evaluate(
    gt_dir: Path = typer.Option(..., "--gt-dir", help="ground-truth poses folder (NN.txt, KITTI format)"),
    est_dir: Path = typer.Option(..., "--est-dir", help="estimated trajectories (NN.txt, KITTI format)"),
    sequences: list[str] | None = typer.Option(
        None, "--sequences", help="sequences to score (default: every NN.txt in --est-dir with a ground truth)"
    ),
    json_path: Path | None = typer.Option(None, "--json", help="write the metrics JSON here"),
    plots: Path | None = typer.Option(
        None, "--plots", help="write trajectory and error-by-length PNGs into this folder"
    ),
):
    """Score trajectories with the KITTI odometry metric, exactly as the official devkit."""
    from .. import atomic
    from ..evaluation import format_table, metrics_json, score_directories
    from ..evaluation.plots import plot_errors_by_length, plot_trajectories
    from ..output_folder import writable_file, writable_folder

    if json_path:
        writable_file(json_path, "--json")
    if plots:
        writable_folder(plots, "--plots")
    scores = score_directories(gt_dir, est_dir, split_values(sequences))
    metrics = metrics_json(scores)
    typer.echo(format_table(metrics))
    typer.echo("t_rel, r_rel: devkit mean over 100-800 m segments; ATE after SE(3) alignment; RPE per frame")
    if json_path:
        atomic.write_json(json_path, metrics)
    if plots:
        for s in scores:
            plot_trajectories(
                plots / f"{s.name}_trajectory.png", s.gt, {est_dir.name: s.est}, title=f"sequence {s.name}"
            )
            plot_errors_by_length(
                plots / f"{s.name}_errors_by_length.png",
                {est_dir.name: s.segments.by_length()},
                title=f"sequence {s.name}",
            )
