"""`jisa replay --verify` reproduces every output of every agent of a real session, and
finds a single changed byte or a single dropped input."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
from collections import Counter
from pathlib import Path

import pytest

from bus_schema import Envelope
from bus_schema.events import HelpRequest, LoadSample
from coordinator.session.processes import cli_command
from recorder.replay import verify

from .tools import rewrite

pytestmark = pytest.mark.integration
GOLDEN = Path(__file__).resolve().parents[1] / "golden"


def test_launched_session_replays_without_divergence(launched: Path, tmp_path: Path) -> None:
    report = verify(launched)
    assert report.ok
    assert {a.agent for a in report.agents} == {"load1", "load2", "asker", "supervisor"}
    assert all(a.outputs_compared > 0 and a.checkpoints >= 1 for a in report.agents)
    assert sum(a.outputs_compared for a in report.agents) >= 2 * 20 * 40
    out = tmp_path / "verify.json"
    res = subprocess.run(cli_command("replay", str(launched), "--verify", "--json", str(out)),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "no divergence" in res.stdout
    assert json.loads(out.read_text())["ok"] is True


def test_one_changed_byte_is_found_and_named(launched: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"

    def flip(env: Envelope) -> Envelope:
        b = env.body
        if env.source == "load2" and isinstance(b, LoadSample) and b.index == 17:
            payload = bytearray(b.payload)
            payload[3] ^= 0x01
            return dataclasses.replace(env, body=LoadSample(b.index, bytes(payload)))
        return env

    assert rewrite(launched, bad, flip) == 1
    report = verify(bad)
    assert not report.ok
    [d] = report.divergences
    assert (d.agent, d.kind) == ("load2", "load.sample")
    assert list(d.fields) == ["payload"]
    res = subprocess.run(cli_command("replay", str(bad), "--verify"), capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 1
    assert "DIVERGENCE" in res.stdout and "load2" in res.stdout and "payload" in res.stdout


def test_one_dropped_input_is_found(launched: Path, tmp_path: Path) -> None:
    bad = tmp_path / "dropped.mcap"
    dropped = rewrite(launched, bad, lambda e: None if isinstance(e.body, HelpRequest)
                      and e.body.request_id == "ask-2" else e)
    assert dropped == 1
    report = verify(bad)
    assert not report.ok
    # The asker's recorded outputs skip one it does produce on replay; the supervisor
    # consumed an input that is no longer in the recording.
    first = {}
    for d in report.divergences:
        first.setdefault(d.agent, d)
    assert set(first) == {"asker", "supervisor"}
    assert "not in the recording" in first["supervisor"].what
    assert set(first["asker"].fields) & {"request_id", "state_digest"}


@pytest.mark.parametrize("name", ["load-session.mcap", "puzzle-session.mcap"])
def test_golden_recording_still_replays(name: str) -> None:
    """Recordings made by older builds: replay of old recordings must keep working."""
    report = verify(GOLDEN / name)
    assert report.ok, "\n".join(d.describe() for d in report.divergences)
    assert sum(a.outputs_compared for a in report.agents) > 100


def test_inspect_folds_the_golden_puzzle_session(tmp_path: Path) -> None:
    res = subprocess.run(cli_command("inspect", str(GOLDEN / "puzzle-session.mcap"), "--out",
                                     str(tmp_path), "--at", "5"), capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "merge_approval" in res.stdout and "puzzle1" in res.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["sim_seconds"] <= 5.0
    assert set(summary["puzzles"]) == {"puzzle1", "puzzle2"}
    assert (tmp_path / "puzzle1-largest-cluster.png").stat().st_size > 1000
    full = tmp_path / "end"
    done = subprocess.run(cli_command("inspect", str(GOLDEN / "puzzle-session.mcap"), "--out",
                                      str(full)), check=True, capture_output=True, text=True,
                          timeout=120, env={**os.environ, "COLUMNS": "200"})
    assert (full / "puzzle2-solved.png").exists()
    # the per-puzzle table: accuracy next to the counts, as in summary.json
    row = next(line for line in done.stdout.splitlines() if "skimage:coffee" in line)
    cells = [c.strip() for c in row.strip("│ ").split("│")]
    assert cells[:4] == ["puzzle2", "skimage:coffee", "100.0%", "100.0%"]
    assert cells[4] == "13" and cells[9] == "0"  # 13 requests, none open
    assert json.loads((full / "summary.json").read_text())["puzzles"]["puzzle2"]["solved"]


def test_replay_publish_with_a_live_replacement(launched: Path, tmp_path: Path) -> None:
    from tests.integration.harness import BusHarness

    h = BusHarness(tmp_path, "replay-fixture-replay")
    try:
        out = tmp_path / "replayed.mcap"
        h.recorder(out)
        res = subprocess.run(cli_command("replay", str(launched), "--publish", "--rate", "0",
                                         "--replace", "supervisor", "--connect", h.hub),
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stdout + res.stderr
    finally:
        h.close()
    from recorder.reader import iter_recorded

    events = [r.envelope for r in iter_recorded(out)]
    original = next(r for r in verify(launched).agents if r.agent == "supervisor")
    answers = [e for e in events if e.source == "supervisor" and e.kind == "help.response"]
    assert answers, "the live supervisor answered the replayed requests"
    assert len(answers) >= original.outputs_compared - 1
    assert sum(1 for e in events if e.kind == "load.sample") == 2 * 20 * 40


def test_same_seed_same_outputs_across_multi_process_sessions(tmp_path: Path) -> None:
    """Lockstep rounds make whole sessions deterministic, not only each agent."""
    from recorder.reader import read_envelopes
    from recorder.replay import output_digests

    digests, kinds = [], []
    for i in range(2):
        out = tmp_path / f"run{i}"
        res = subprocess.run(cli_command("launch", "--scenario", "load", "--out", str(out),
                                         "--seed", "11", "--sim-seconds", "1.5", "--rate", "0"),
                             capture_output=True, text=True, timeout=180)
        assert res.returncode == 0, res.stdout + res.stderr
        events = read_envelopes(out / "session.mcap")
        digests.append(output_digests(events))
        # What each source published, heartbeats aside (wall-clock paced): says where two
        # runs part if the digests do (a missing bye, an extra tick).
        kinds.append(Counter((e.source, e.body.KIND) for e in events
                             if e.body.KIND != "agent.heartbeat"))
        assert verify(out / "session.mcap").ok
    assert set(digests[0]) == {"load1", "load2", "asker", "supervisor"}
    assert digests[0] == digests[1], (kinds[0] - kinds[1], kinds[1] - kinds[0])
