"""The `benchmark` command: every method on every sequence, the paper's Table 1 and runtime table."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import THREADS_HELP, app, default_threads, split_values
from .odometry import INIT_HELP, OPTION_HELP, VERTICAL_HELP

CLASSIC = ["zero-motion", "icp-po2po", "icp-po2pl", "gicp", "kiss-icp"]


def paper_split(layout: str, sequences: list[str] | None, train: list[str] | None, test: list[str] | None):
    """The paper's split for `--layout paper` (None for `sequences`), or one line for a mix-up."""
    from ..datasets import sequence_name
    from ..errors import ConfigError
    from ..odometry.benchmark import PaperSplit

    if layout not in ("sequences", "paper"):
        raise ConfigError(f"--layout: unknown layout '{layout}' (choose sequences or paper)")
    if layout == "sequences":
        if train or test:
            raise ConfigError("--train-sequences and --test-sequences belong to --layout paper")
        return None
    if sequences:
        raise ConfigError("--layout paper runs --train-sequences and --test-sequences; leave out --sequences")
    default = PaperSplit()
    return PaperSplit(
        tuple(sequence_name(s) for s in train) if train else default.train,
        tuple(sequence_name(s) for s in test) if test else default.test,
    )


def check_suite(suite: str | None, data: Path | None, sequences, frames: str | None, layout: str) -> None:
    """One line where --suite and the options that choose data are mixed up, or neither is given."""
    from ..errors import ConfigError

    if suite is None:
        if data is None:
            raise ConfigError("--data: give the sequences to run, or --suite stress")
        return
    if suite != "stress":
        raise ConfigError(f"--suite: unknown suite '{suite}' (choose stress)")
    clashing = [name for name, given in (("--data", data), ("--sequences", sequences), ("--frames", frames)) if given]
    if layout != "sequences":
        clashing.append("--layout")
    if clashing:
        raise ConfigError(f"--suite stress simulates its own drives and frames; leave out {', '.join(clashing)}")


@app.command()
def benchmark(
    data: Path | None = typer.Option(
        None, "--data", help="KITTI-layout root (or any layout `odometry` reads); not with --suite"
    ),
    out: Path = typer.Option(..., "--out", help="output folder: table.md, results.json, config.yaml, plots/, runs/"),
    sequences: list[str] | None = typer.Option(
        None, "--sequences", help="sequences to run (default: all under --data)"
    ),
    methods: list[str] | None = typer.Option(
        None, "--methods", help="methods to compare (default: the classic baselines and kiss-icp)"
    ),
    checkpoint: Path | None = typer.Option(None, "--checkpoint", help="network checkpoint (net, net+mapping)"),
    frames: str | None = typer.Option(
        None, "--frames", help="run a slice A:B of every sequence; a step (0:1200:3, ::3) runs every third sweep"
    ),
    init: str | None = typer.Option(None, "--init", help=INIT_HELP),
    option: list[str] | None = typer.Option(None, "--option", help=OPTION_HELP + "; METHOD.KEY=VALUE for one method"),
    method_config: Path | None = typer.Option(
        None, "--method-config", help="YAML of method options, e.g. a benchmark folder's config.yaml"
    ),
    vertical_correction: float = typer.Option(0.0, "--vertical-correction", metavar="DEG", help=VERTICAL_HELP),
    threads: int | None = typer.Option(None, "--threads", min=1, help=THREADS_HELP),
    device: str = typer.Option("cpu", "--device", help="cpu or cuda (network methods)"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bars"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace the results --out already holds"),
    layout: str = typer.Option(
        "sequences", "--layout", help="table.md's accuracy table: sequences (one column each) or paper (Table 1)"
    ),
    train_sequences: list[str] | None = typer.Option(
        None, "--train-sequences", help="--layout paper: the training sequences, averaged (default 00-06)"
    ),
    test_sequences: list[str] | None = typer.Option(
        None, "--test-sequences", help="--layout paper: the test sequences, each and averaged (default 07-10)"
    ),
    suite: str | None = typer.Option(
        None,
        "--suite",
        help="stress: simulated drives where the last motion is a poor guess (2 and 1 Hz, aggressive driving, "
        "dropped sweeps) beside a 10 Hz control, simulated into OUT/data; no --data",
    ),
):
    """Run several methods on several sequences; write table.md, results.json, config.yaml and plots."""
    from ..datasets import list_sequences
    from ..errors import ConfigError
    from ..odometry import Runtime, make_method
    from ..odometry.benchmark import run_benchmark
    from ..odometry.method import canonical_names, refuse_unused_device
    from ..odometry.method_config import chosen_options
    from ..odometry.stress_suite import METHODS as STRESS_METHODS
    from ..odometry.stress_suite import run_suite
    from ..output_folder import BENCHMARK, SUITE, prepare_output
    from ..threads import choose_threads

    check_suite(suite, data, sequences, frames, layout)
    policy = choose_threads(threads, default_threads())
    threads = policy.threads
    split = paper_split(layout, sequences, split_values(train_sequences), split_values(test_sequences))
    if suite is None:
        names = split.sequences if split else split_values(sequences) or list_sequences(data) or [None]
    chosen = canonical_names(split_values(methods) or (list(STRESS_METHODS) if suite else CLASSIC))
    twice = sorted({name for name in chosen if chosen.count(name) > 1})
    if twice:
        raise ConfigError(f"--methods: {', '.join(twice)} named twice (constant-velocity is zero-motion)")
    options = chosen_options(chosen, option, method_config, checkpoint=checkpoint, init=init)
    runtime = Runtime(threads=threads, device=device)
    # fail on a bad checkpoint, a missing extra or a device no method uses before hours of running
    refuse_unused_device(device, [make_method(method, options[method], runtime) for method in chosen])
    if suite:
        prepare_output(out, SUITE, overwrite)
        run_suite(out, chosen, options, runtime=runtime, progress=not quiet, thread_policy=policy)
        typer.echo((out / "table.md").read_text())
        return
    prepare_output(out, BENCHMARK, overwrite)
    run_benchmark(
        data,
        names,
        chosen,
        out,
        options,
        frames=frames,
        runtime=runtime,
        progress=not quiet,
        vertical_correction_deg=vertical_correction,
        thread_policy=policy,
        split=split,
    )
    typer.echo((out / "table.md").read_text())
