"""End to end: `jisa launch` runs every process of a session and leaves a complete
recording and a summary; a child that fails is named, the session still ends cleanly
and nothing is left running."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import psutil
import pytest
from mcap.reader import make_reader

from coordinator.session.launcher import Launcher
from coordinator.session.plan import AgentPlan, Scenario
from coordinator.session.processes import cli_command
from recorder.reader import iter_recorded
from tests.cli.test_logging import RECORD

pytestmark = pytest.mark.integration


def test_launch_load_scenario_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = subprocess.run(cli_command("launch", "--scenario", "load", "--out", str(out),
                                     "--seed", "3",
                                     "--sim-seconds", "2", "--session-id", "e2e", "-v"),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    # one line of verdict, then where the summary is and what to do next
    verdict = res.stdout.strip().splitlines()
    assert verdict[0].startswith("ok: load (") and "next:" in verdict
    assert any(f"jisa replay {out / 'session.mcap'} --verify" in line for line in verdict)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and summary["mcap_complete"] and summary["seed"] == 3
    assert summary["recorder"]["gaps"] == 0 and summary["recorder"]["lost_agents"] == []
    with open(out / "session.mcap", "rb") as f:
        stats = make_reader(f).get_summary().statistics  # type: ignore[union-attr]
    assert stats is not None and stats.message_count == summary["events_recorded"]
    events = [r.envelope for r in iter_recorded(out / "session.mcap")]
    agents = {"load1", "load2", "asker", "supervisor"}
    assert {e.source for e in events if e.kind == "agent.hello"} == agents
    assert {e.source for e in events if e.kind == "agent.bye"} == agents
    launcher = [e.kind for e in events if e.source == "launcher"]
    assert launcher[0] == "session.start" and launcher[-1] == "session.end"
    by = summary["events_by_kind"]
    assert by["load.sample"] == 2 * 20 * 40  # 2 sources x 20 per tick x 40 ticks
    assert by["help.response"] >= by["help.request"] - 1
    # the load's own block, as every application has one; its work (running) is done
    assert summary["applications"] == ["load"] and summary["reason"] == "done"
    assert summary["load"]["samples_total"] == by["load.sample"]
    assert summary["load"]["requests"] == by["help.request"]
    # every process's records in its own log in the run folder, one line each, named
    # after it, at the level the launcher was given (-v: debug)
    for name in (*agents, "recorder"):
        records = [m.groups() for line in (out / "logs" / f"{name}.log").read_text()
                   .splitlines() if (m := RECORD.match(line))]
        assert ("DEBUG", name, "agents.runtime.bus") in records, name
        assert any(lvl == "INFO" and who == name for lvl, who, _ in records), name
    assert RECORD.match(next(line for line in res.stderr.splitlines()
                             if "coordinator.session.processes" in line))
    # and the launcher's own records beside them
    own = [m.groups() for line in (out / "logs" / "launcher.log").read_text().splitlines()
           if "started recorder" in line and (m := RECORD.match(line))]
    assert own and own[0][2] == "coordinator.session.processes"


def test_launch_rejects_bad_arguments(tmp_path: Path) -> None:
    res = subprocess.run(cli_command("launch", "--scenario", "nope", "--out", str(tmp_path)),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "unknown scenario 'nope'" in res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.parametrize("lockstep", [True, False])
def test_an_interrupted_session_ends_where_its_clock_was(tmp_path: Path,
                                                         lockstep: bool) -> None:
    """Ctrl-C (or SIGTERM) mid-session: session.end and the summary carry the time the
    clock had reached, not 0 (which put session.end before the events it ends)."""
    from rich.console import Console

    class Interrupted(Launcher):
        fired = False

        def _table(self, sim_s: float, ended: str | None = None) -> Any:
            if sim_s >= 1.0 and not self.fired:
                self.fired = True
                raise KeyboardInterrupt
            return super()._table(sim_s, ended)

    sc = Scenario("ctrl-c", "interrupted", (AgentPlan("load1", "load", {"burst": 2}),), 60.0,
                  rate=20.0, lockstep=lockstep)
    result = Interrupted(sc, 0, tmp_path, "ctrl-c", console=Console(quiet=True)).run()
    assert not result.ok and "interrupted" in result.reason
    events = [r.envelope for r in iter_recorded(tmp_path / "session.mcap")]
    end = next(e for e in events if e.kind == "session.end")
    last_clock = max(e.stamp_ns for e in events if e.kind == "clock")
    assert end.stamp_ns >= 1_000_000_000 and end.stamp_ns >= last_clock - 1_000
    assert result.summary["sim_seconds"] == end.stamp_ns / 1e9


def test_failed_agent_is_named_and_nothing_is_orphaned(tmp_path: Path) -> None:
    sc = Scenario("broken", "one agent cannot start",
                  (AgentPlan("load1", "load"), AgentPlan("ghost", "no-such-kind")), 2.0)
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    result = Launcher(sc, 0, tmp_path, "broken1", start_timeout_s=20).run()
    assert not result.ok
    assert "ghost" in result.reason and "unknown agent kind" in result.reason
    assert result.summary["mcap_complete"]
    left = {p.pid for p in psutil.Process().children(recursive=True)} - before
    assert not {p for p in left if psutil.pid_exists(p) and psutil.Process(p).status()
                != psutil.STATUS_ZOMBIE}


def test_launch_through_a_router(tmp_path: Path) -> None:
    """Every process of the session connects to a `jisa router` (the multi-host set-up)
    instead of to loopback peers."""
    from rich.console import Console

    from coordinator.session.processes import Child, free_port, stop_all
    from coordinator.session.scenarios import get_scenario

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = Child("router", cli_command("router", "--listen", endpoint), tmp_path / "r.log")
    router.start()
    _wait_port(int(endpoint.rsplit(":", 1)[1]))
    try:
        sc = get_scenario("load").with_overrides(sim_seconds=1.0, rate=0.0)
        result = Launcher(sc, 4, tmp_path / "run", "routed1", router=endpoint,
                          console=Console(quiet=True)).run()
    finally:
        stop_all([router])
    assert result.ok, result.reason
    assert result.summary["events_by_kind"]["load.sample"] == 2 * 20 * 20
    assert result.summary["recorder"]["gaps"] == 0


def _wait_port(port: int, timeout_s: float = 20.0) -> None:
    import socket
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AssertionError(f"nothing listens on port {port}")


def test_a_session_id_already_on_the_router_is_refused(tmp_path: Path) -> None:
    """Two sessions with one id on one router would hear each other's events (and end on
    each other's session.end): the second launcher refuses to start, naming who is
    there; default ids differ even when started in the same second."""
    from agents.runtime.bus import BusConfig, liveliness_key, open_session
    from coordinator.session.launcher import LaunchError, default_session_id
    from coordinator.session.processes import free_port

    assert default_session_id("load", 0) != default_session_id("load", 0)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(BusConfig(mode="router", listen=(endpoint,)))
    other = open_session(BusConfig(mode="client", connect=(endpoint,)))
    try:
        token = other.liveliness().declare_token(liveliness_key("taken", "robot"))
        sc = Scenario("tiny", "one echo supervisor", (AgentPlan("supervisor", "echo"),),
                      sim_seconds=1.0)
        with pytest.raises(LaunchError, match=r"'taken' is already running .* robot"):
            Launcher(sc, 0, tmp_path / "run", "taken", router=endpoint).run()
        assert not (tmp_path / "run" / "session.mcap").exists()
        token.undeclare()
    finally:
        other.close()
        router.close()
