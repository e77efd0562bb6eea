"""Command-line entry points (placeholder module; filled in by its package's work)."""

from __future__ import annotations

import typer

app = typer.Typer(no_args_is_help=True)


def bench() -> None:
    """Not yet built."""
    raise typer.Exit(code=2)
