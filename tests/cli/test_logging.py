"""Diagnostics go through `logging` to stderr in one line each: -v/-q on every command
set how many, a child inherits its parent's level, and RUST_LOG starts zenoh's own log
in every process that opens the bus."""

from __future__ import annotations

import logging
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from agents.runtime.logs import LEVEL_ENV, env_level, level_of
from coordinator.session.processes import cli_command

#: wall time (UTC), level, process, logger: message
RECORD = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z (DEBUG|INFO|WARNING|ERROR|"
                    r"CRITICAL) (\S+) ([\w.]+): .+$")


def test_v_and_q_step_the_level() -> None:
    assert level_of(0, 0) == logging.INFO
    assert level_of(1, 0) == level_of(3, 0) == logging.DEBUG
    assert level_of(0, 1) == logging.WARNING and level_of(0, 2) == logging.ERROR
    assert level_of(1, 1) == logging.INFO


def test_the_level_a_child_inherits(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(LEVEL_ENV, "WARNING")
    assert env_level() == logging.WARNING
    monkeypatch.setenv(LEVEL_ENV, "10")
    assert env_level() == logging.DEBUG
    monkeypatch.setenv(LEVEL_ENV, "nonsense")
    assert env_level() == logging.INFO


def _record(tmp_path: Path, before: tuple[str, ...] = (), after: tuple[str, ...] = (),
            env: dict[str, str] | None = None) -> tuple[str, str]:
    """`jisa [BEFORE] record ... [AFTER]` for a moment (it opens the bus, logs, and stops
    on SIGTERM): its stdout and stderr."""
    out = tmp_path / f"r{len(list(tmp_path.iterdir()))}.mcap"
    base = {k: v for k, v in os.environ.items() if k not in (LEVEL_ENV, "RUST_LOG")}
    proc = subprocess.Popen(
        cli_command(*before, "record", "--session", "logs", "-o", str(out), *after),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**base, **(env or {})})
    deadline = time.monotonic() + 60
    while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    return stdout, stderr


def _records(stderr: str) -> list[tuple[str, str, str]]:
    return [m.groups() for line in stderr.splitlines() if (m := RECORD.match(line))]


def test_v_and_q_change_what_reaches_stderr(tmp_path: Path) -> None:
    default = _records(_record(tmp_path)[1])
    assert ("INFO", "record", "recorder.node") in default
    assert all(level != "DEBUG" for level, _, _ in default)
    verbose = _records(_record(tmp_path, after=("-v",))[1])
    assert ("DEBUG", "record", "agents.runtime.bus") in verbose
    assert ("INFO", "record", "recorder.node") in verbose
    # before the command too (the counts of a command line add up)
    before = _records(_record(tmp_path, before=("-v",))[1])
    assert ("DEBUG", "record", "agents.runtime.bus") in before
    assert _records(_record(tmp_path, after=("-q",))[1]) == []
    # the command's own output is not a diagnostic: it stays
    assert '"recorded": ' in _record(tmp_path, after=("-qq",))[1]


def test_rust_log_starts_zenohs_own_log(tmp_path: Path) -> None:
    stdout, _ = _record(tmp_path, env={"RUST_LOG": "debug"})
    assert re.search(r"DEBUG.*zenoh", stdout), stdout[:2000]
    quiet, _ = _record(tmp_path)
    assert "zenoh" not in quiet


def test_every_command_takes_v_and_q() -> None:
    import typer

    from coordinator.cli.app import app

    def walk(command: object, path: str) -> list[str]:
        params = {opt for p in command.params for opt in p.opts}  # type: ignore[attr-defined]
        missing = [] if {"-v", "--verbose", "-q", "--quiet"} <= params else [path]
        for name, sub in getattr(command, "commands", {}).items():
            missing += walk(sub, f"{path} {name}")
        return missing

    root = typer.main.get_command(app)
    assert len(getattr(root, "commands", {})) > 10
    assert walk(root, "jisa") == []
