"""`jisa launch --profile FILE`: a supervisor's answer profile refused with one line when
it cannot be used, before any process starts; created, carried into the next session,
recorded in the agents' hello, and replayed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from coordinator.cli.app import app
from coordinator.session.profiles import read_profile
from recorder.reader import read_envelopes
from recorder.replay import verify

runner = CliRunner()


@pytest.mark.parametrize("text, says", [
    ("{", "not JSON"),
    (json.dumps({"jisa_profile": 7, "supervisor": "alice"}), "written by another version"),
    (json.dumps({"jisa_profile": 1, "supervisor": "alice",
                 "tasks": {"merge_approval": {"asked": "many"}}}), "asked must be a number"),
])
def test_a_profile_that_cannot_be_used_is_refused_before_anything_runs(
        tmp_path: Path, text: str, says: str) -> None:
    bad = tmp_path / "alice.json"
    bad.write_text(text)
    res = runner.invoke(app, ["launch", "--scenario", "puzzle", "--out", str(tmp_path / "s"),
                              "--profile", str(bad)])
    assert res.exit_code == 2
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: --profile") and says in lines[0]
    assert not (tmp_path / "s" / "session.mcap").exists()
    assert bad.read_text() == text  # left as it was


def _launch(out: Path, profile: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "coordinator.cli.app", "launch", "--scenario", "puzzle",
         "--image", "skimage:chelsea", "--out", str(out), "--profile", str(profile),
         "--session-id", out.name],
        capture_output=True, text=True, timeout=240, check=False)
    assert done.returncode == 0, done.stderr[-2000:]


@pytest.mark.integration
def test_a_profile_is_learned_carried_into_the_next_session_and_replayed(
        tmp_path: Path) -> None:
    profile = tmp_path / "alice.json"
    _launch(tmp_path / "first", profile)
    first = read_profile(profile)
    assert first.supervisor == "alice"
    merges = first.tasks["merge_approval"]
    assert merges.asked > 0 and merges.predicted > 0  # the agent's own p_error, recorded
    _launch(tmp_path / "second", profile)
    # the second session's puzzle agent started from the first's profile: recorded
    events = read_envelopes(tmp_path / "second" / "session.mcap")
    hello = next(e.body for e in events if e.kind == "agent.hello" and e.source == "puzzle1")
    assert hello.config["learn_from_answers"] is True  # type: ignore[attr-defined]
    assert hello.config["profile"] == first.to_json()  # type: ignore[attr-defined]
    assert verify(tmp_path / "second" / "session.mcap").ok
    second = read_profile(profile)
    assert second.tasks["merge_approval"].asked > merges.asked * second.forget
