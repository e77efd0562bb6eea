"""The wheel is the product: built from the tree, installed apart from the checkout, it
runs a whole multi-process session (every process from the installed files)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from recorder.reader import read_envelopes

pytestmark = pytest.mark.integration


@pytest.mark.timeout(240)
def test_the_installed_wheel_runs_a_session_outside_the_checkout(jisa_site: Path,
                                                                 tmp_path: Path) -> None:
    site = jisa_site
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = elsewhere / "run"
    done = subprocess.run(
        [sys.executable, "-m", "coordinator.cli.app", "launch", "--scenario",
         "puzzle-autonomous", "--out", str(out), "--session-id", "from-the-wheel"],
        capture_output=True, text=True, timeout=180, check=False, cwd=elsewhere, env=env)
    assert done.returncode == 0, done.stdout[-1500:] + done.stderr[-1500:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["puzzle"]["solved"] == 2
    # every process ran the installed files: their hello names the code of `site`
    probe = subprocess.run(
        [sys.executable, "-c", "import agents.runtime.version as v; print(v.__file__); "
         "print(v.code_version())"], capture_output=True, text=True, timeout=60,
        check=False, cwd=elsewhere, env=env)
    where, version = probe.stdout.split()
    assert Path(where).is_relative_to(site)
    hellos = {e.body.code_version for e in read_envelopes(out / "session.mcap")  # type: ignore[attr-defined]
              if e.kind == "agent.hello"}
    assert hellos == {version}
