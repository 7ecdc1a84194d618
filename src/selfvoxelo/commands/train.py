"""The `train` command: self-supervised training of the network on sweeps alone."""

from __future__ import annotations

import os
import time
from pathlib import Path

import typer

from ..cli import THREADS_HELP, app, default_threads, split_values


def duration(seconds: float) -> str:
    """`seconds` as a person reads it: 42 s, 3.5 min, 2.1 h."""
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.1f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"


@app.command()
def train(
    config: str = typer.Option(..., "--config", help="built-in config (paper, small) or a YAML file"),
    data: Path = typer.Option(..., "--data", help="KITTI-layout root (or any layout `odometry` reads)"),
    sequences: list[str] | None = typer.Option(None, "--sequences", help="training sequences (poses are never read)"),
    out: Path = typer.Option(..., "--out", help="run folder: config.yaml, checkpoints/, log.csv, tb/"),
    max_steps: int | None = typer.Option(
        None, "--max-steps", help="optimiser steps (default: the config's train.max_steps)"
    ),
    minutes: float | None = typer.Option(None, "--minutes", help="stop after this much training time"),
    resume: bool = typer.Option(False, "--resume", help="continue from RUN/checkpoints/last.pt"),
    init_from: Path | None = typer.Option(
        None,
        "--init-from",
        help="fine-tune: a new run that starts from this "
        "checkpoint's weights (same architecture and grid; the voxel cap may differ)",
    ),
    teacher: Path | None = typer.Option(
        None,
        "--teacher",
        help="a folder of trajectories (NN.txt, as odometry writes them) of another method on the "
        "training sweeps: L_tr and L_fs then score the network against its motions (docs/getting_started.md)",
    ),
    validation: str | None = typer.Option(None, "--val-sequence", help="held-out sequence under --data for validation"),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda"),
    threads: int | None = typer.Option(None, "--threads", min=1, help=THREADS_HELP),
    seed: int | None = typer.Option(None, "--seed", help="the run's random seed (default: the config's train.seed)"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="start afresh in an --out that holds a run (its checkpoints, log and events go)"
    ),
):
    """Train SelfVoxeLO without ground truth; checkpoints, log.csv and TensorBoard events go to --out."""

    from ..config import load_config
    from ..datasets import list_sequences, sequence_name
    from ..errors import ConfigError
    from ..output_folder import TRAINING, prepare_output, writable_folder
    from ..threads import choose_threads
    from ..training import Trainer

    if resume and overwrite:
        raise ConfigError("--resume continues the run in --out and --overwrite replaces it: choose one")
    began = time.monotonic()
    policy = choose_threads(threads, default_threads())
    cfg = load_config(config)
    if seed is not None:
        if resume:
            raise ConfigError("--seed: a resumed run keeps the seed it began with; leave --seed out")
        cfg = cfg.model_copy(update={"train": cfg.train.model_copy(update={"seed": seed})})
    if int(os.environ.get("RANK", "0")) != 0:
        pass  # under torchrun, rank 0 alone checks and writes the folder
    elif resume:
        writable_folder(out)
    else:
        prepare_output(out, TRAINING, overwrite)
    held_out = sequence_name(validation) if validation else None
    names = split_values(sequences) or [s for s in list_sequences(data) if s != held_out] or [None]
    summary = Trainer(
        cfg,
        data,
        names,
        out,
        max_steps=max_steps,
        minutes=minutes,
        resume=resume,
        device=device,
        validation=validation,
        progress=not quiet,
        init_from=init_from,
        thread_policy=policy,
        teacher=teacher,
    ).run()
    state = "interrupted" if summary.interrupted else "done"
    best = f", best validation score {summary.best_score:.4g}" if summary.best_score is not None else ""
    sessions = " over every session of the run" if resume else ""
    typer.echo(
        f"{state}: {summary.steps} steps, {duration(summary.elapsed_s)} of training{sessions}; "
        f"the command took {duration(time.monotonic() - began)}{best}; checkpoints in {summary.last.parent}"
    )
    if summary.interrupted:
        raise typer.Exit(130)
