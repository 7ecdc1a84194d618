"""The `checkpoint` commands: what a checkpoint holds, and its inference settings changed."""

from __future__ import annotations

from pathlib import Path

import typer

from ..cli import app

checkpoint_app = typer.Typer(no_args_is_help=True, help="Show a checkpoint, or change its inference settings.")
app.add_typer(checkpoint_app, name="checkpoint")


def describe(path: Path) -> str:
    """The checkpoint's architecture, inference settings, training runs and code version, as YAML."""
    import yaml

    from ..model.checkpoint import load_checkpoint, stored_config

    state = load_checkpoint(path)
    config = stored_config(state, path)
    training = state.get("training", {})
    report = {
        "checkpoint": str(path),
        "config": config.name,
        "code_version": state.get("code_version", "unknown"),
        "steps": training.get("step"),
        "training_runs": state.get("runs", "not recorded"),
        "inference": config.inference.model_dump(mode="json"),
        "architecture": {
            "preprocess": config.preprocess.model_dump(mode="json"),
            "model": config.model.model_dump(mode="json"),
        },
        "entries": sorted(state),
    }
    return yaml.safe_dump(report, sort_keys=False)


@checkpoint_app.command("show")
def show(path: Path = typer.Argument(..., help="a checkpoint (.pt)")):
    """Print a checkpoint's inference settings, training runs, architecture and code version."""
    typer.echo(describe(path), nl=False)


@checkpoint_app.command("set")
def set_(
    path: Path = typer.Argument(..., help="a checkpoint (.pt), rewritten in place"),
    assignments: list[str] = typer.Argument(
        ..., metavar="KEY=VALUE...", help="inference settings, e.g. refine_passes=1"
    ),
):
    """Change a checkpoint's inference settings (the architecture is fixed by the weights)."""
    from ..model.checkpoint import set_inference
    from ..odometry.method_config import parse_assignment

    keys = {}
    for text in assignments:
        section, key, value = parse_assignment(text)
        keys[key if section in (None, "inference") else f"{section}.{key}"] = value
    config = set_inference(path, **keys)
    changed = ", ".join(f"{key}={getattr(config.inference, key)!r}" for key in keys)
    typer.echo(f"{path}: inference {changed}")
