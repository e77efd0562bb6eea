"""Running `jisa` commands in-process for the CLI tests: the exit code and what the
command wrote to stderr (a traceback is a test failure, not an exit code)."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from coordinator.cli.app import app

GOLDEN_LOAD = Path(__file__).resolve().parent / "golden" / "load-session.mcap"
"""A small recorded load session (the golden recording) to run commands on."""
_runner = CliRunner()


def run_cli(*args: str) -> tuple[int, str]:
    res = _runner.invoke(app, list(args))
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res.exit_code, res.stderr
