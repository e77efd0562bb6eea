from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from coordinator.session.processes import cli_command


@pytest.fixture(scope="session")
def launched(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One real default-scenario session, shared by the replay tests."""
    out = tmp_path_factory.mktemp("launched")
    res = subprocess.run(cli_command("launch", "--scenario", "load", "--out", str(out),
                                     "--seed", "5",
                                     "--sim-seconds", "2", "--session-id", "replay-fixture"),
                         capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stdout + res.stderr
    return out / "session.mcap"
