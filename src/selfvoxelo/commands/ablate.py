"""The `ablate` command: the paper's loss ablation (Table 3) and epsilon sweep (Fig. 3c)."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import THREADS_HELP, app, default_threads, split_values


@app.command()
def ablate(
    data: Path = typer.Option(..., "--data", help="KITTI-layout root"),
    train: list[str] = typer.Option(..., "--train", help="training sequences (poses never read)"),
    test: list[str] = typer.Option(..., "--test", help="held-out sequences, scored with the KITTI metric"),
    out: Path = typer.Option(..., "--out", help="output folder: table.md, results.json, epsilon.png, runs/"),
    minutes: float = typer.Option(3.0, "--minutes", help="training time of each variant"),
    max_steps: int | None = typer.Option(None, "--max-steps", help="train each variant this many steps instead"),
    config: str = typer.Option("small", "--config", help="config every variant starts from"),
    epsilons: list[str] | None = typer.Option(
        None, "--epsilons", help="epsilon values of the sweep (default 0 0.1 0.5 1)"
    ),
    eval_frames: str | None = typer.Option(None, "--eval-frames", help="score only frames A:B of each sequence"),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda"),
    threads: int | None = typer.Option(None, "--threads", min=1, help=THREADS_HELP),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bars"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace the results --out already holds"),
):
    """Train the loss variants of the paper's Table 3 and an epsilon sweep, each for --minutes (or
    --max-steps); write their table."""
    from ..config import load_config
    from ..output_folder import ABLATION, prepare_output
    from ..threads import choose_threads
    from ..training.ablation import EPSILONS, run_ablation

    policy = choose_threads(threads, default_threads())
    prepare_output(out, ABLATION, overwrite)
    values = tuple(float(e) for e in split_values(epsilons)) if epsilons else EPSILONS
    run_ablation(
        load_config(config),
        data,
        split_values(train),
        split_values(test),
        out,
        None if max_steps else minutes,
        values,
        device,
        eval_frames,
        progress=not quiet,
        max_steps=max_steps,
        thread_policy=policy,
    )
    typer.echo((out / "table.md").read_text())
