"""A full disk mid-session: one line that names it, no 0-byte summary.json, no
traceback, and a recording that `jisa recover` completes."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from coordinator.session.processes import cli_command
from recorder.reader import read_envelopes

pytestmark = pytest.mark.integration


def test_a_full_disk_is_one_line_and_the_recording_recovers(small_disk: Path,
                                                            tmp_path: Path) -> None:
    out = small_disk / "run"
    done = subprocess.run(cli_command("launch", "--scenario", "load", "--out", str(out),
                                      "--session-id", "full-disk"),
                          capture_output=True, text=True, timeout=180, check=False)
    assert done.returncode != 0
    assert "Traceback" not in done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "No space left on device" in errors[0]
    summary = out / "summary.json"
    if summary.exists():  # whole or absent, never empty
        assert json.loads(summary.read_text())["ok"] is False
    # what was written is a recording, completed by recover (elsewhere: this disk is full)
    fixed = tmp_path / "fixed.mcap"
    done = subprocess.run(cli_command("recover", str(out / "session.mcap"), "-o", str(fixed)),
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    events = read_envelopes(fixed)
    assert any(e.kind == "session.start" for e in events)
