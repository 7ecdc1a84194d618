"""The `methods` command: every odometry method and its options."""

from __future__ import annotations

import typer

from ..cli import app


def method_table() -> str:
    from ..odometry.method import available_methods, method_spec

    lines = []
    for name in available_methods():
        spec = method_spec(name)
        lines.append(f"{name}: {spec.summary}")
        for key, field in spec.options.model_fields.items():
            lines.append(f"    {key} = {field.default!r}: {field.description}")
    return "\n".join(lines)


@app.command()
def methods():
    """List the odometry methods and their options (set with --option KEY=VALUE)."""
    typer.echo(method_table())
