"""Sessions that survive their processes (DESIGN.md rule 8): agents, the coordinator and
the recorder killed with SIGKILL mid-session are restarted, rebuild from the recording,
and the session's outputs equal the uninterrupted run's, byte for byte."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import psutil
import pytest
from rich.console import Console

from coordinator.session.chaos import Chaos
from coordinator.session.launcher import Launcher
from coordinator.session.plan import Scenario
from coordinator.session.puzzle_scenarios import puzzle_scenario
from coordinator.session.scenarios import get_scenario
from recorder.node import RECORDER_ID
from recorder.reader import read_envelopes, read_recording
from recorder.replay import output_digests, verify
from tests.jisa_puzzle.helpers import SMALL

pytestmark = pytest.mark.integration


def _puzzle(rate: float = 5.0) -> Scenario:
    # Paced (rate 5: about 8 s of wall time) so that kills land mid-session.
    return puzzle_scenario("jisa", SMALL, agent={"sc_policy": "entropy", "sc_threshold": 3.0},
                           supervisor={"sa_interval_s": 1.0}).with_overrides(rate=rate)


def _run(sc: Scenario, out: Path, victims: dict[str, int] | None = None,
         seed: int = 0, budget: int | None = None) -> tuple[Launcher, Chaos | None]:
    launcher = Launcher(sc, 3, out, out.name, console=Console(quiet=True),
                        restart_budget=budget)
    chaos = None
    if victims:
        baseline = read_envelopes(out.parent / "baseline" / "session.mcap")
        chaos = Chaos.drawn(launcher, baseline, victims, seed).start()
    launcher.result = launcher.run()  # type: ignore[attr-defined]
    return launcher, chaos


def _same_as_baseline(tmp_path: Path, name: str, chaos: Chaos) -> dict:  # type: ignore[type-arg]
    summary = read_json(tmp_path / name / "summary.json")
    assert summary["ok"], summary["reason"]
    restarted = Counter({a: len(v) for a, v in summary["restarts"].items()})
    assert restarted == chaos.killed and sum(chaos.killed.values()) >= 2
    base = output_digests(read_envelopes(tmp_path / "baseline" / "session.mcap"))
    assert output_digests(read_envelopes(tmp_path / name / "session.mcap")) == base
    assert verify(tmp_path / name / "session.mcap").ok
    rec = read_recording(tmp_path / name / "session.mcap")
    assert not rec.damage.damaged and rec.raw.complete
    assert summary["recorder"]["gaps"] == 0 and summary["recording_problems"] == []
    # every agent's events, from its hello to its bye, with no seq missing
    for source in base:
        seqs = sorted(e.seq for e in rec.envelopes if e.source == source)
        assert seqs == list(range(len(seqs)))
        assert any(e.kind == "agent.bye" and e.source == source for e in rec.envelopes)
    return summary


def read_json(path: Path) -> dict:  # type: ignore[type-arg]
    import json

    return json.loads(path.read_text())  # type: ignore[no-any-return]


def test_a_puzzle_session_survives_sigkills_of_every_process(tmp_path: Path) -> None:
    """Two kills each of both puzzle agents, the coordinator, the supervisor and the
    recorder: the session completes ok, equal to the uninterrupted run."""
    sc = _puzzle()
    _run(sc, tmp_path / "baseline")
    victims = {"coordinator": 2, "puzzle1": 2, "puzzle2": 2, "supervisor": 2, RECORDER_ID: 2}
    _, chaos = _run(sc, tmp_path / "chaos", victims, seed=7)
    assert chaos is not None
    summary = _same_as_baseline(tmp_path, "chaos", chaos)
    assert summary["puzzle"]["solved"] == 2
    # what each new process was told, and what it said
    logs = tmp_path / "chaos" / "logs"
    for name, n in chaos.killed.items():
        if name != RECORDER_ID:
            assert (logs / f"{name}.resume-{n}.json").exists()
            assert "rebuilt from" in (logs / f"{name}.restart-{n}.log").read_text()
    # the recorders' files were carried on into one, then cleared away
    assert not list(logs.glob("session.recorder-*.mcap"))
    # one agent.restarted per restart that took (a recorder killed again before it had
    # carried the recording on is tried again: its failed try is in the summary only)
    restarted = [e for e in read_envelopes(tmp_path / "chaos" / "session.mcap")
                 if e.kind == "agent.restarted"]
    took = Counter({a: sum("failed" not in r for r in v)
                    for a, v in summary["restarts"].items()})
    assert Counter(e.body.agent_id for e in restarted) == took  # type: ignore[attr-defined]


def test_a_slam_session_survives_sigkills_of_every_process(tmp_path: Path) -> None:
    """Two kills each of the robot, the world, the headset, the coordinator, the
    supervisor and the recorder."""
    sc = get_scenario("slam").with_overrides(sim_seconds=40.0)
    _run(sc, tmp_path / "baseline")
    victims = {"robot": 2, "world": 2, "coordinator": 2, "arhmd": 2, "supervisor": 2,
               RECORDER_ID: 2}
    _, chaos = _run(sc, tmp_path / "chaos", victims, seed=3)
    assert chaos is not None
    _same_as_baseline(tmp_path, "chaos", chaos)


def test_past_its_restart_budget_a_death_ends_the_session(tmp_path: Path) -> None:
    sc = _puzzle()
    _run(sc, tmp_path / "baseline")
    launcher, chaos = _run(sc, tmp_path / "spent", {"puzzle1": 2}, seed=1, budget=1)
    result = launcher.result  # type: ignore[attr-defined]
    assert chaos is not None and chaos.killed["puzzle1"] == 2
    assert not result.ok
    assert "puzzle1 killed by signal SIGKILL (restart budget of 1 spent)" in result.reason
    assert len(result.summary["restarts"]["puzzle1"]) == 1
    assert result.summary["mcap_complete"]


def test_a_dead_launcher_leaves_no_process_and_a_recording_recover_completes(
        tmp_path: Path) -> None:
    out = tmp_path / "run"
    launch = subprocess.Popen(
        [sys.executable, "-m", "coordinator.cli.app", "launch", "--scenario", "slam",
         "--out", str(out), "--session-id", "dies"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (
            (out / "session.mcap").exists() and (out / "session.mcap").stat().st_size > 200_000):
        time.sleep(0.1)
    children = psutil.Process(launch.pid).children(recursive=True)
    assert children
    launch.send_signal(signal.SIGKILL)
    launch.wait(10)
    _, alive = psutil.wait_procs(children, timeout=10)
    assert not alive, [p.cmdline() for p in alive]
    assert not read_recording(out / "session.mcap").raw.complete
    fixed = tmp_path / "fixed.mcap"
    res = subprocess.run([sys.executable, "-m", "coordinator.cli.app", "recover",
                          str(out / "session.mcap"), "-o", str(fixed)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    rec = read_recording(fixed)
    assert rec.raw.complete and not rec.damage.damaged
    assert verify(fixed).ok
