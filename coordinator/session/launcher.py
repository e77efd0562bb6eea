"""`jisa launch`: run every process of a session and leave `session.mcap` and
`summary.json` behind.

Order: the launcher opens the hub Zenoh session (the endpoint every child connects to),
starts the recorder and waits for its liveliness token, starts the agents (each its own
OS process) and waits until all are alive, publishes `session.start`, drives the session
clock (it is the clock source of sessions without a simulator) until the scenario's
simulated duration is over, publishes `session.end`, stops the agents (SIGTERM, so each
says `agent.bye`), then the recorder (which finishes the file). If a child fails to
start or dies, it says which and why, still ends the session cleanly, and exits
non-zero; in a lockstep session it first restarts it, up to the restart budget
(`restarts.py`).

`secure`: the hub is a Zenoh router requiring a user and password, every child is its
client with credentials of its own (a 0600 file in a private temporary directory, named
by an environment variable, removed at the end), and the router's access control rules
say who may publish what (see `agents.runtime.bus.session_access_control`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import shutil
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh
from rich.console import Console
from rich.live import Live
from rich.table import Table

from agents.runtime.bus import (
    CREDENTIALS_ENV,
    BusConfig,
    open_session,
)
from agents.runtime.ports import OutputPort
from agents.runtime.reducer import agent_seed
from agents.runtime.version import code_version
from bus_schema import key_expr, session_selector
from bus_schema.events import (
    AgentSync,
    Clock,
    RecorderFlushed,
    SessionEnd,
    SessionStart,
)
from coordinator.session.bus_access import running_agents, write_bus_files
from coordinator.session.lockstep import next_tick
from coordinator.session.plan import Scenario
from coordinator.session.processes import Child, cli_command, open_hub, stop_all
from coordinator.session.restarts import Restarts
from coordinator.session.summary import application_summaries, end_reason, session_summary
from coordinator.session.watch import BusWatch
from recorder.node import RECORDER_ID

log = logging.getLogger(__name__)

LAUNCHER_ID = "launcher"
MAX_ROUNDS = 100_000  # rounds of one tick: far below the 1 ms between ticks
VIEWER_ID = "viewer"
class LaunchError(RuntimeError):
    """The session could not start at all (no bus); nothing was launched."""


@dataclass
class LaunchResult:
    ok: bool
    reason: str
    out_dir: Path
    summary: dict[str, Any]


def _wait_exit(children: list[Child], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(c.poll() is None for c in children):
        time.sleep(0.02)


def default_session_id(scenario: str, seed: int) -> str:
    """Scenario, seed, time and a random suffix: two sessions started in the same second
    on one router must not share an id (they would hear each other's events)."""
    import secrets

    return f"{scenario}-{seed}-{time.strftime('%Y%m%dT%H%M%S')}-{secrets.token_hex(3)}"


class Launcher(Restarts):
    def __init__(self, scenario: Scenario, seed: int, out_dir: Path, session_id: str,
                 router: str | None = None, console: Console | None = None,
                 start_timeout_s: float = 30.0, live_view: list[str] | None = None,
                 secure: bool = False, zenoh_config: Path | None = None,
                 restart_budget: int | None = None,
                 placement: dict[str, list[str]] | None = None,
                 heartbeat_s: float | None = None) -> None:
        self.scenario = scenario
        self.heartbeat_s = heartbeat_s
        """The agents' heartbeat period in wall seconds (None: the agent's default)."""
        self.seed = seed
        self.out_dir = out_dir
        self.session = session_id
        self.router = router
        self.console = console or Console(stderr=True)
        self.start_timeout_s = start_timeout_s
        self.children: list[Child] = []
        self.watch = BusWatch()
        self.sim_ns = 0
        """The clock's latest tick (kept for the summary of an interrupted session)."""
        self.live_view = live_view
        """Extra arguments of a `jisa view --live` child (e.g. ["--url", URL] or
        ["-o", FILE]); None: no live viewer."""
        self.secure = secure
        self.zenoh_config = zenoh_config
        """A user's Zenoh file for the hub and (through ZENOH_CONFIG) every child."""
        self.hub = ""
        """The endpoint the session's own bus listens on (once `run` has chosen it; none
        with `router`: the session then has no bus of its own)."""
        self.bus_files: dict[str, Path] = {}
        """`secure`: the hub's overlay ("hub") and each process's credentials file, while
        the session runs."""
        self.placement = dict(placement or {})
        """Per child (an agent id or `recorder`), a command its process runs under: a
        remote shell, a network namespace, ... (it must reach the bus itself)."""
        unknown = sorted(set(self.placement) - {RECORDER_ID, *(a.agent_id
                                                               for a in scenario.agents)})
        if unknown:
            raise LaunchError(f"cannot place {', '.join(unknown)}: the scenario runs "
                              f"{', '.join([RECORDER_ID, *(a.agent_id for a in scenario.agents)])}")
        self.restart_budget = scenario.restart_budget if restart_budget is None \
            else restart_budget
        self.restarts: dict[str, list[dict[str, Any]]] = {}
        """Per agent, each restart: when (simulated s), why, and from which output."""
        self.mcap_path = out_dir / "session.mcap"
        self.recordings_aside: list[Path] = []
        """The files of recorders that died, carried on by their successors..."""
        self.backfills: list[Path] = []
        """... and what the launcher handed those (both go once the recording is whole)."""

    # ------------------------------------------------------------ the bus

    def _write_bus_files(self, processes: list[str]) -> Path:
        """`secure`: the credentials and rules (`bus_access.write_bus_files`)."""
        reserved = {LAUNCHER_ID, RECORDER_ID, VIEWER_ID}
        clash = sorted(reserved & {a.agent_id for a in self.scenario.agents})
        if clash:
            raise LaunchError(f"agent id {', '.join(clash)} is the launcher's own (a secure "
                              "bus gives every process its own identity): rename it")
        where, self.bus_files = write_bus_files(self.session, self.scenario, processes)
        return where

    def _child_env(self, name: str) -> dict[str, str]:
        env = {} if self.zenoh_config is None else {"ZENOH_CONFIG": str(self.zenoh_config)}
        if name in self.bus_files:
            env[CREDENTIALS_ENV] = str(self.bus_files[name])
        return env

    # ------------------------------------------------------------ helpers

    def _placed(self, name: str) -> list[str]:
        """The command a child's process runs under (`placement`), e.g. `ssh host`."""
        return list(self.placement.get(name, ()))

    def _child_bus_args(self, hub: str) -> list[str]:
        # `hub`: the router every child is a client of (the session's, or the user's);
        # no peer-to-peer link bypasses it, so the access rules see everything and a
        # delivery is all or nothing.
        return ["--mode", "client", "--connect", hub]

    def _wait_alive(self, names: set[str], children: list[Child]) -> str | None:
        """None when every name is alive; otherwise why not."""
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            for c in children:
                if c.poll() is not None:
                    return f"{c.describe_death()}"
            with self.watch.lock:
                hellos = set(self.watch.hellos) | {RECORDER_ID, VIEWER_ID}
                if names <= self.watch.alive and names <= hellos:
                    return None
            time.sleep(0.02)
        with self.watch.lock:
            missing = sorted(names - self.watch.alive)
        return f"not alive after {self.start_timeout_s:.0f} s: {', '.join(missing)}"

    def _table(self, sim_s: float, ended: str | None = None) -> Table:
        """The live box. `ended`: the session's end reason, once it has one (the
        scenario's limit is then no progress figure: a session that finished its work
        early is complete)."""
        t = Table(title=f"session {self.session} ({self.scenario.name})", show_header=False)
        with self.watch.lock:
            alive = sorted(self.watch.alive)
            t.add_row("agents alive", f"{len(alive)}: {', '.join(alive)}" if alive
                      else "none yet (starting)" if ended is None else "none (stopped)")
            t.add_row("events on the bus", str(self.watch.events))
            t.add_row("pending requests", str(len(self.watch.pending)))
        if ended is None:
            t.add_row("simulated time", f"{sim_s:.1f} s (at most "
                      f"{self.scenario.sim_seconds:.0f} s; ends when its work is done)")
        else:
            t.add_row("simulated time", f"{sim_s:.1f} s: ended ({ended})")
        return t

    # ------------------------------------------------------------ the session

    def run(self) -> LaunchResult:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        mcap_path = self.mcap_path
        logs = self.out_dir / "logs"
        t0 = time.monotonic()
        user_file = None if self.zenoh_config is None else str(self.zenoh_config)
        bus_dir = None
        if self.secure:
            if self.router:
                raise LaunchError("a secure session runs its own router: it cannot use "
                                  "--router (that router's own configuration decides who "
                                  "may publish)")
            names = [RECORDER_ID, *([VIEWER_ID] if self.live_view is not None else []),
                     *(a.agent_id for a in self.scenario.agents)]
            bus_dir = self._write_bus_files(names)

        def bus_at(hub: str) -> BusConfig:
            # The launcher's session is the router every process is a client of: what it
            # has seen, everyone subscribed gets, even from a process killed mid-send
            # (peers each get their copy straight from the publisher, so one killed
            # mid-send can leave some without it; a restarted agent then waits forever).
            return BusConfig(mode="router", listen=(hub,), config_file=user_file,
                             overlays=(str(self.bus_files["hub"]),) if self.secure else ())

        hub = ""
        try:
            if self.router:
                z = open_session(BusConfig(mode="client", connect=(self.router,),
                                           config_file=user_file))
            else:
                hub, z = open_hub(bus_at)
        except zenoh.ZError as exc:
            if bus_dir is not None:
                shutil.rmtree(bus_dir, ignore_errors=True)
            where = self.router or hub or "a loopback port"
            raise LaunchError(f"cannot open the bus at {where}: {exc}") from None
        self.hub = hub
        try:
            return self._run(z, self.router or hub, t0, mcap_path, logs)
        finally:
            if bus_dir is not None:
                shutil.rmtree(bus_dir, ignore_errors=True)
                self.bus_files.clear()

    def _run(self, z: zenoh.Session, hub: str, t0: float, mcap_path: Path,
             logs: Path) -> LaunchResult:
        if self.router:  # a shared bus: the session id must be free on it
            taken = running_agents(z, self.session)
            if taken:
                z.close()
                raise LaunchError(f"session {self.session!r} is already running on "
                                  f"{self.router} (agents {', '.join(taken)}): give another "
                                  "--session-id")
        sub = z.declare_subscriber(session_selector(self.session), self.watch.on_sample)
        live = z.liveliness().declare_subscriber(
            session_selector(self.session), self.watch.on_liveliness, history=True)
        sync_sub = z.declare_subscriber(
            "jisa-ctl" + key_expr(self.session, "*", AgentSync.STREAM)[len("jisa"):],
            self.watch.on_sync)
        self.watch.keep_unflushed = self.scenario.lockstep and self.restart_budget > 0
        flushed_sub = z.declare_subscriber(
            "jisa-ctl" + key_expr(self.session, RECORDER_ID,
                                  RecorderFlushed.STREAM)[len("jisa"):],
            self.watch.on_flushed)
        port = OutputPort(z, self.session, LAUNCHER_ID)
        ok, reason = True, "completed"
        sim_ns = 0
        meta = {
            "scenario": self.scenario.name, "seed": self.seed,
            "agents": [{"id": a.agent_id, "kind": a.kind, "config": a.config,
                        "seed": agent_seed(self.seed, a.agent_id)} for a in self.scenario.agents],
            "code_version": code_version(), "packages": _package_versions(),
        }
        meta_path = self.out_dir / "session-config.json"
        try:
            meta_path.write_text(json.dumps(meta, indent=2))
        except OSError as exc:
            z.close()
            raise LaunchError(f"cannot write {meta_path}: {exc.strerror or exc}") from None
        recorder = Child(RECORDER_ID, self._placed(RECORDER_ID) + cli_command(
            "record", "--session", self.session, "--out", str(mcap_path),
            "--metadata", str(meta_path), "--stats", str(self.out_dir / "recorder-stats.json"),
            *self._child_bus_args(hub)), logs / "recorder.log", env=self._child_env(RECORDER_ID))
        agents = [
            Child(a.agent_id, self._placed(a.agent_id) + cli_command(
                "agent", a.kind, "--id", a.agent_id, "--session", self.session,
                "--seed", str(agent_seed(self.seed, a.agent_id)),
                "--config", json.dumps(a.config),
                *(["--lockstep"] if self.scenario.lockstep else []),
                *([] if self.heartbeat_s is None else ["--heartbeat-s", str(self.heartbeat_s)]),
                *self._child_bus_args(hub)),
                logs / f"{a.agent_id}.log", env=self._child_env(a.agent_id))
            for a in self.scenario.agents
        ]
        self.children = [recorder, *agents]
        self.agent_children = agents
        try:
            with Live(self._table(0), console=self.console, refresh_per_second=4,
                      transient=False) as display:
                recorder.start()
                why = self._wait_alive({RECORDER_ID}, [recorder])
                if why is None and self.live_view is not None:
                    viewer = Child(VIEWER_ID, cli_command(
                        "view", "--live", self.session, *self.live_view,
                        *self._child_bus_args(hub)), logs / "viewer.log",
                        env=self._child_env(VIEWER_ID))
                    self.children.append(viewer)
                    viewer.start()
                    why = self._wait_alive({VIEWER_ID}, [viewer])
                if why is None:
                    for c in agents:
                        c.start()
                    why = self._wait_alive({a.agent_id for a in self.scenario.agents},
                                           self.children)
                if why is not None:
                    ok, reason = False, f"start failed: {why}"
                else:
                    port.emit(SessionStart(
                        scenario=self.scenario.name, seed=self.seed,
                        agents=tuple(a.agent_id for a in self.scenario.agents),
                        config=self.scenario.start_config(),
                    ), 0)
                    for body in self.scenario.initial_events(self.seed):
                        port.emit(body, 0)
                    log.debug("session %s started: %d agents; their logs in %s",
                              self.session, len(agents), logs)
                    try:
                        drive = (self._drive_lockstep if self.scenario.lockstep
                                 else self._drive_clock)
                        ok, reason, sim_ns = drive(port, display)
                    except KeyboardInterrupt:
                        # The session ends where the clock was, not at time 0.
                        ok, reason, sim_ns = False, "interrupted (SIGINT/SIGTERM)", self.sim_ns

                port.emit(SessionEnd(reason=reason, ok=ok), sim_ns)
                log.debug("session.end at simulated %.3f s: %s", sim_ns / 1e9, reason)
                display.update(self._table(sim_ns / 1e9, reason))
                # Agents stop by themselves on session.end; signals only for stragglers
                # (a signal that lands while a process finalises kills it outright).
                agents = self.agent_children  # restarted ones in place of the dead
                _wait_exit(agents, 10.0)
                stop_all(agents)
                stop_all([c for c in self.children if c.name == VIEWER_ID], timeout_s=30.0)
                stop_all([c for c in self.children if c.name == RECORDER_ID],
                         timeout_s=30.0)
        finally:
            stop_all(self.children, timeout_s=5.0)
            port.close()
            sub.undeclare()
            sync_sub.undeclare()
            flushed_sub.undeclare()
            live.undeclare()
            z.close()
        for c in agents:
            if ok and not c.stopped_by_us:
                ok, reason = False, c.describe_death()
            elif c.exit_code not in (0, None) and c.stopped_by_us and ok:
                ok, reason = False, f"{c.name} did not stop cleanly: {c.describe_death()}"
        summary = self._summary(ok, reason, mcap_path, sim_ns, time.monotonic() - t0)
        if summary["mcap_complete"] and not summary["recording_problems"]:
            # Carried on into the complete recording: the dead recorders' files go.
            for p in [*self.recordings_aside, *self.backfills]:
                p.unlink(missing_ok=True)
        _write_summary(self.out_dir / "summary.json", summary)
        return LaunchResult(summary["ok"], summary["reason"], self.out_dir, summary)

    def _drive_clock(self, port: OutputPort, display: Live) -> tuple[bool, str, int]:
        sc = self.scenario
        tick_ns = int(sc.tick_s * 1e9)
        end_ns = int(sc.sim_seconds * 1e9)
        wall0 = time.monotonic()
        sim_ns = 0
        last_draw = 0.0
        while sim_ns < end_ns:
            sim_ns += tick_ns
            self.sim_ns = sim_ns
            if sc.rate > 0:
                delay = wall0 + sim_ns / 1e9 / sc.rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            port.emit(Clock(rate=sc.rate), sim_ns)
            for c in self.children:
                if c.poll() is not None:
                    return False, c.describe_death(), sim_ns
            if time.monotonic() - last_draw > 0.25:
                display.update(self._table(sim_ns / 1e9))
                last_draw = time.monotonic()
        return True, "completed", sim_ns

    def _drive_lockstep(self, port: OutputPort, display: Live) -> tuple[bool, str, int]:
        """Ticks made of rounds (see `Clock`): a round starts when every event of the
        previous one has been delivered and processed; a tick ends with a round that
        produced nothing. With rate 0 and no agent that wants every tick, the clock
        jumps straight to the next pending timer."""
        sc = self.scenario
        tick_ns = int(sc.tick_s * 1e9)
        end_ns = int(sc.sim_seconds * 1e9)
        names = [a.agent_id for a in sc.agents]
        wall0 = time.monotonic()
        sim_ns = last_marker = 0
        last_draw = 0.0
        while sim_ns < end_ns:
            sim_ns = self.sim_ns = next_tick(sim_ns, last_marker, tick_ns, end_ns, sc.rate,
                                             self.watch.every_tick(names),
                                             self.watch.next_timer(names))
            if sc.rate > 0:
                delay = wall0 + sim_ns / 1e9 / sc.rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            rnd = 0
            while True:
                with self.watch.lock:
                    before = self.watch.data_events
                marker_ns = last_marker = sim_ns + rnd  # round r of tick t happens at t + r ns
                # The expectations must include the launcher's own last events (tasks).
                while self.watch.seen_from(LAUNCHER_ID) < port.published:
                    time.sleep(0.0002)
                port.emit(Clock(rate=sc.rate, round=rnd,
                                expect=self.watch.expectations(names)), marker_ns)
                while not self.watch.quiescent(names, marker_ns, rnd):
                    dead = self._dead()
                    if dead:
                        why = self._restart(dead, marker_ns, rnd, port)
                        if why is not None:
                            return False, why, sim_ns
                    time.sleep(0.0005)
                with self.watch.lock:
                    produced = self.watch.data_events - before
                if produced == 0:
                    break
                rnd += 1
                if rnd >= MAX_ROUNDS:
                    return False, f"tick {sim_ns / 1e9:.3f} s did not settle in {MAX_ROUNDS} " \
                        "rounds (agents keep answering each other)", sim_ns
            if time.monotonic() - last_draw > 0.25:
                display.update(self._table(sim_ns / 1e9))
                last_draw = time.monotonic()
            with self.watch.lock:
                if sc.is_done(self.watch.seen):
                    return True, "done", sim_ns
        return True, "completed", sim_ns

    def _summary(self, ok: bool, reason: str, mcap_path: Path, sim_ns: int,
                 wall_s: float) -> dict[str, Any]:
        from recorder.reader import NotMcapError, envelopes, recording_problems, scan

        stats_path = self.out_dir / "recorder-stats.json"
        rec_stats = json.loads(stats_path.read_text()) if stats_path.exists() else {}
        by_kind: Counter[str] = Counter()
        complete = False
        raw = None
        if mcap_path.exists():
            # a recorder that died at once may leave an empty file
            with contextlib.suppress(NotMcapError):
                raw = scan(mcap_path)
            if raw is not None:
                complete = raw.complete
                kinds = {cid: ch.metadata.get("kind", "?") for cid, ch in raw.channels.items()}
                for m in raw.messages:
                    by_kind[kinds.get(m.channel_id, "?")] += 1
        # Every application's block, also of a session whose recording is missing or
        # cut short (its figures then say what the recording holds: possibly nothing).
        blocks = application_summaries(self.scenario, envelopes(raw) if raw is not None
                                       else [])
        reason = end_reason(reason, self.scenario)
        # A session whose recording holds invalid (quarantined) or lost events is not ok.
        problems = recording_problems(raw, rec_stats)
        if ok and problems:
            ok, reason = False, "; ".join(problems)
        return session_summary({
            "session": self.session, "scenario": self.scenario.name, "seed": self.seed,
            "ok": ok, "reason": reason, "mcap": str(mcap_path), "mcap_complete": complete,
            "recording_problems": problems,
            "sim_seconds": sim_ns / 1e9, "wall_seconds": round(wall_s, 3),
            "agents": {c.name: {"exit_code": c.exit_code} for c in self.children},
            "recorder": rec_stats, "events_by_kind": dict(sorted(by_kind.items())),
            "requests_open_at_end": sorted(self.watch.pending),
            "restarts": self.restarts,
            "events_recorded": sum(by_kind.values()),
        }, blocks)


def _package_versions() -> dict[str, str]:
    from importlib import metadata

    out = {}
    for name in ("jisa", "eclipse-zenoh", "mcap", "msgpack", "numpy", "rerun-sdk"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _write_summary(path: Path, summary: dict[str, Any]) -> None:
    """Write the summary whole or not at all (never a 0-byte summary.json): a full disk
    is one line, naming how the session itself ended."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(json.dumps(summary, indent=2))
        tmp.replace(path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        # The reason's first line: a dead child's reason goes on with the tail of its
        # log, which is in logs/ (and may itself say `error: ...`).
        ended = (str(summary.get("reason")).splitlines() or [""])[0].rstrip(":")
        raise LaunchError(f"cannot write {path}: {exc.strerror or exc} (the session "
                          f"ended: {ended}; the recording is "
                          f"{path.parent / 'session.mcap'})") from None
