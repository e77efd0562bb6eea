"""Lockstep rounds are made of what the agents produce, not of what wall time places:
two runs of one seed, with heartbeats landing in the middle of rounds, record the same
events. (A heartbeat counted as a round's work made the launcher run one more round, so
the same seed recorded other clocks, byes and, now and then, answers.)"""

from __future__ import annotations

from pathlib import Path

import pytest
from rich.console import Console

from coordinator.session.launcher import Launcher
from coordinator.session.scenarios import get_scenario
from recorder.reader import iter_recorded

pytestmark = pytest.mark.integration


def _run(out: Path, name: str) -> tuple[list[tuple[str, str, int]], int]:
    sc = get_scenario("load").with_overrides(sim_seconds=1.0, rate=0.0)
    result = Launcher(sc, 5, out, name, console=Console(quiet=True), heartbeat_s=0.002).run()
    assert result.ok, result.reason
    events = [r.envelope for r in iter_recorded(out / "session.mcap")]
    beats = sum(e.kind == "agent.heartbeat" for e in events)
    return sorted((e.source, e.kind, e.stamp_ns) for e in events
                  if e.kind != "agent.heartbeat"), beats


def test_two_runs_with_heartbeats_inside_rounds_record_the_same(tmp_path: Path) -> None:
    first, beats = _run(tmp_path / "a", "beats-a")
    second, _ = _run(tmp_path / "b", "beats-b")
    assert beats > 50  # every agent beat many times while the rounds ran
    assert first == second
