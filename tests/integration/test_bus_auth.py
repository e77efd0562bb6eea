"""A secure session (`Launcher(secure=True)`): the hub is a Zenoh router that requires a
user and password and whose access control rules say who may publish what. A process
without credentials cannot join; one holding an agent's credentials cannot answer as
the supervisor nor end the session; the session's result is that of an undisturbed
run."""

from __future__ import annotations

import stat
from pathlib import Path
from typing import Any

import pytest
import zenoh
from rich.console import Console
from rich.live import Live

from agents.runtime.bus import BusConfig, open_session
from agents.runtime.ports import OutputPort
from bus_schema import session_selector
from bus_schema.events import HelpResponse, SessionEnd
from coordinator.session.bus_access import running_agents
from coordinator.session.launcher import Launcher, LaunchError
from coordinator.session.plan import AgentPlan, Scenario
from coordinator.session.scenarios import get_scenario
from recorder.reader import iter_recorded

pytestmark = pytest.mark.integration

WALL_CLOCK_KINDS = {"agent.heartbeat"}
"""Kinds published on wall-clock timers: their number depends on how long a run took."""


def _scenario() -> Scenario:
    return get_scenario("load").with_overrides(sim_seconds=1.0, rate=0.0)


def _heard(z: zenoh.Session, session: str, wait_s: float = 0.5) -> list[str]:
    import time

    got: list[str] = []
    sub = z.declare_subscriber(session_selector(session), lambda s: got.append(str(s.key_expr)))
    time.sleep(wait_s)
    sub.undeclare()
    return got


def _attack(session: str, hub: str, files: dict[str, Path]) -> dict[str, Any]:
    """What strangers and an agent's credentials can do on the session's bus."""
    out: dict[str, Any] = {"modes": {n: stat.S_IMODE(p.stat().st_mode)
                                     for n, p in files.items()}}
    # No credentials, as a client: the router refuses the link, so the session fails.
    for name, cfg in (("no-credentials", BusConfig(mode="client", connect=(hub,))),):
        try:
            open_session(cfg).close()
            out[name] = "connected"
        except zenoh.ZError:
            out[name] = "refused"
    # No credentials, as a peer (opens without its link): it hears nothing, and what it
    # publishes reaches nobody.
    z = open_session(BusConfig(mode="peer", connect=(hub,)))
    try:
        out["stranger_links"] = list(z.info.routers_zid()) + list(z.info.peers_zid())
        OutputPort(z, session, "launcher").emit(SessionEnd(reason="forged", ok=False), 0)
        out["stranger_heard"] = _heard(z, session)
    finally:
        z.close()
    # The asker's user name with a wrong password.
    wrong = files["asker"].with_name("wrong.json")
    wrong.write_text('{"transport": {"auth": {"usrpwd": {"user": "asker", '
                     '"password": "not-it"}}}}')
    try:
        open_session(BusConfig(mode="client", connect=(hub,), overlays=(str(wrong),))).close()
        out["wrong-password"] = "connected"
    except zenoh.ZError:
        out["wrong-password"] = "refused"
    # The asker's own credentials: it joins (it sees the agents), but its answers as the
    # supervisor, as itself, and its session.end are dropped by the router.
    z = open_session(BusConfig(mode="client", connect=(hub,), overlays=(str(files["asker"]),)))
    try:
        out["insider_sees"] = running_agents(z, session)
        for source in ("supervisor", "asker"):
            port = OutputPort(z, session, source)
            port.emit(HelpResponse(f"forged-{source}", "decline", source), 0)
            port.close()
        OutputPort(z, session, "launcher").emit(SessionEnd(reason="forged", ok=False), 0)
        import time

        time.sleep(0.5)
    finally:
        z.close()
    return out


class _Attacked(Launcher):
    report: dict[str, Any]

    def _drive_lockstep(self, port: OutputPort, display: Live) -> tuple[bool, str, int]:
        self.report = _attack(self.session, self.hub, dict(self.bus_files))
        return super()._drive_lockstep(port, display)


def _outcome(run_dir: Path) -> list[tuple[str, str, int]]:
    events = [r.envelope for r in iter_recorded(run_dir / "session.mcap")]
    return sorted((e.source, e.kind, e.stamp_ns) for e in events
                  if e.kind not in WALL_CLOCK_KINDS)


def test_secure_session_refuses_strangers_and_forgeries(tmp_path: Path) -> None:
    quiet = Console(quiet=True)
    attacked = _Attacked(_scenario(), 5, tmp_path / "secure", "auth1", console=quiet,
                         secure=True)
    result = attacked.run()
    assert result.ok, result.reason
    report = attacked.report
    assert report["no-credentials"] == "refused" and report["wrong-password"] == "refused"
    assert report["stranger_links"] == [] and report["stranger_heard"] == []
    assert set(report["insider_sees"]) >= {"asker", "supervisor", "load1", "load2"}
    assert set(report["modes"].values()) == {0o600}
    assert not attacked.bus_files  # the credentials are gone with the session
    events = [r.envelope for r in iter_recorded(tmp_path / "secure" / "session.mcap")]
    forged = [e for e in events if isinstance(e.body, HelpResponse)
              and e.body.request_id.startswith("forged")]
    assert forged == []
    ends = [(e.source, e.body.reason) for e in events if isinstance(e.body, SessionEnd)]
    # the recording keeps the clock's word; the summary says the load's work is done
    assert ends == [("launcher", "completed")] and result.reason == "done"
    assert result.summary["events_by_kind"]["help.response"] >= 1  # the real answers came
    assert result.summary["recording_problems"] == []

    plain = Launcher(_scenario(), 5, tmp_path / "plain", "auth2", console=quiet).run()
    assert plain.ok, plain.reason
    assert _outcome(tmp_path / "secure") == _outcome(tmp_path / "plain")
    assert {k: v for k, v in result.summary["events_by_kind"].items()
            if k not in WALL_CLOCK_KINDS} == \
        {k: v for k, v in plain.summary["events_by_kind"].items() if k not in WALL_CLOCK_KINDS}


def test_secure_session_rules() -> None:
    """Who may publish what, as written for the router."""
    from agents.runtime.bus import session_access_control

    acl = session_access_control("s1", {"asker": False, "supervisor": True, "recorder": False})
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s["usernames"] for s in acl["subjects"]}
    assert all(subjects.values())  # a subject without usernames would match everyone
    own = {subjects[p["subjects"][0]][0]: rules[p["rules"][0]]["key_exprs"]
           for p in acl["policies"] if p["id"].startswith("own-")}
    assert own["asker"] == ["jisa/s1/asker/**", "jisa-ctl/s1/asker/**"]
    non = next(p for p in acl["policies"] if p["id"] == "non-responders")
    assert subjects[non["subjects"][0]] == ["asker", "recorder"]
    assert "jisa/s1/*/help_response" in rules["responders-only"]["key_exprs"]
    assert "jisa/s1/*/session_end" in rules["launcher-only"]["key_exprs"]


def test_secure_session_needs_its_own_router(tmp_path: Path) -> None:
    sc = Scenario("x", "x", (AgentPlan("load1", "load"),), 1.0)
    with pytest.raises(LaunchError, match="own router"):
        Launcher(sc, 0, tmp_path, "auth3", router="tcp/127.0.0.1:1", secure=True).run()
    sc = Scenario("x", "x", (AgentPlan("recorder", "load"),), 1.0)
    with pytest.raises(LaunchError, match="rename it"):
        Launcher(sc, 0, tmp_path, "auth4", secure=True).run()
