from __future__ import annotations

from typer.testing import CliRunner

from coordinator.cli.app import app


def test_launch_refuses_an_unknown_supervisor() -> None:
    res = CliRunner().invoke(app, ["launch", "--supervisor", "robot"])
    assert res.exit_code == 2
    assert "--supervisor must be sim or console" in res.output


def test_console_command_is_listed() -> None:
    res = CliRunner().invoke(app, ["console", "--help"])
    assert res.exit_code == 0 and "--token" in res.output and "--lockstep" in res.output
