from __future__ import annotations

import re
from typing import Any

import pytest
import zenoh
from typer.testing import CliRunner

from agents.runtime.bus import BusConfig
from coordinator.cli.app import app


def _plain(text: str) -> str:
    """Help text without the colour codes and the boxes' line breaks."""
    return " ".join(re.sub(r"\x1b\[[0-9;]*m|[│╭╮╰╯─]", " ", text).split())


def test_launch_refuses_an_unknown_supervisor() -> None:
    res = CliRunner().invoke(app, ["launch", "--supervisor", "robot"])
    assert res.exit_code == 2
    assert "--supervisor must be sim or console" in res.output


def test_console_command_is_listed() -> None:
    res = CliRunner().invoke(app, ["console", "--help"])
    assert res.exit_code == 0 and "--token" in res.output and "--lockstep" in res.output
    assert "--allow-host" in res.output and "HTTPS" in res.output


def test_the_router_listens_on_loopback_unless_told(monkeypatch: pytest.MonkeyPatch
                                                    ) -> None:
    """The endpoint the router opens by default (the session itself is not opened: the
    stand-in refuses, as zenoh does when it cannot listen)."""
    opened: list[BusConfig] = []

    def refuse(cfg: BusConfig, *args: Any, **kwargs: Any) -> None:
        opened.append(cfg)
        raise zenoh.ZError("not opened by this test")

    monkeypatch.setattr("agents.runtime.bus.open_session", refuse)
    res = CliRunner().invoke(app, ["router"])
    assert res.exit_code == 2, res.output
    assert [c.listen for c in opened] == [("tcp/127.0.0.1:7447",)]
    assert [c.mode for c in opened] == ["router"]
    res = CliRunner().invoke(app, ["router", "--listen", "tcp/0.0.0.0:7447"])
    assert opened[-1].listen == ("tcp/0.0.0.0:7447",)
    help_text = _plain(CliRunner().invoke(app, ["router", "--help"]).output)
    assert "default tcp/127.0.0.1:7447" in help_text
    assert "--listen tcp/0.0.0.0:7447" in help_text
