"""`jisa launch`: run every process of a session and leave `session.mcap` and
`summary.json` behind.

Order: the launcher opens the hub Zenoh session (the endpoint every child connects to),
starts the recorder and waits for its liveliness token, starts the agents (each its own
OS process) and waits until all are alive, publishes `session.start`, drives the session
clock (it is the clock source of sessions without a simulator) until the scenario's
simulated duration is over, publishes `session.end`, stops the agents (SIGTERM, so each
says `agent.bye`), then the recorder (which finishes the file). If a child fails to
start or dies, it says which and why, still ends the session cleanly, and exits
non-zero.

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
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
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
from agents.runtime.intake import key_source
from agents.runtime.ports import OutputPort
from agents.runtime.reducer import agent_seed
from agents.runtime.resume import ResumePoint
from agents.runtime.version import code_version
from bus_schema import BusSchemaError, decode, decode_header, key_expr, session_selector
from bus_schema.events import (
    AgentHello,
    AgentRestarted,
    AgentSync,
    Clock,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    RecorderFlushed,
    SessionEnd,
    SessionStart,
)
from coordinator.session.bus_access import running_agents, write_bus_files
from coordinator.session.lockstep import next_tick
from coordinator.session.plan import Scenario
from coordinator.session.processes import Child, cli_command, free_port, open_hub, stop_all
from coordinator.session.summary import application_summaries, end_reason, session_summary
from recorder.continuation import write_backfill

log = logging.getLogger(__name__)

LAUNCHER_ID = "launcher"
MAX_ROUNDS = 100_000  # rounds of one tick: far below the 1 ms between ticks
NOT_REBUILT = frozenset({"console"})
"""Agent kinds whose outputs do not follow from their recorded inputs alone."""
SETTLE_S = 0.3
"""A dead agent's last events still on the wire land within this (wall seconds)."""
RECORDER_ID = "recorder"
VIEWER_ID = "viewer"
class LaunchError(RuntimeError):
    """The session could not start at all (no bus); nothing was launched."""


@dataclass
class LaunchResult:
    ok: bool
    reason: str
    out_dir: Path
    summary: dict[str, Any]


_DECODED = frozenset({AgentHello.KIND, HelpRequest.KIND, HelpResponse.KIND, HelpTimeout.KIND})


@dataclass
class _Watch:
    """What the launcher sees of the bus: progress figures, and for lockstep the
    subscriptions of every agent (from its `agent.hello`), the deliveries each agent is
    owed, what each agent published, and its latest `agent.sync`."""

    events: int = 0
    data_events: int = 0
    by_kind: Counter[str] = field(default_factory=Counter)
    pending: set[str] = field(default_factory=set)
    closed: set[str] = field(default_factory=set)
    alive: set[str] = field(default_factory=set)
    hellos: dict[str, AgentHello] = field(default_factory=dict)
    expected: dict[str, Counter[str]] = field(default_factory=dict)
    """Per agent, per source: events the launcher saw that the agent subscribes to."""
    observed_from: Counter[str] = field(default_factory=Counter)
    syncs: dict[str, AgentSync] = field(default_factory=dict)
    seen: set[tuple[str, str]] = field(default_factory=set)
    _match: dict[str, tuple[str, ...]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)
    keep_unflushed: bool = False
    """Keep a copy of every event until the recorder says it is on disk (a restarted
    recorder gets what its predecessor lost)."""
    unflushed: dict[str, deque[tuple[int, str, bytes, int]]] = field(default_factory=dict)
    """Per source, (seq, key, bytes, receive wall time) of the events not yet flushed."""
    prune: bool = True
    """Whether a `recorder.flushed` lets go of what it acknowledges: not from a recorder
    that is being restarted until it has been taken on (if it fails, its file is not
    the recording, and what it acknowledged must still be handed to the next)."""
    recorder_starts: int = 0
    """Recorders that said they listen (their control port's first event)."""
    recorder_acks: int = 0
    """`recorder.flushed` of the latest recorder after that first."""

    def _receivers(self, topic: str, source: str) -> tuple[str, ...]:
        got = self._match.get(topic)
        if got is None:
            k = zenoh.KeyExpr(topic)
            got = tuple(a for a, h in self.hellos.items()
                        if any(zenoh.KeyExpr(i).intersects(k) for i in h.inputs))
            self._match[topic] = got
        return tuple(a for a in got if a != source)

    def on_sample(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        try:
            h = decode_header(data)
            full = decode(data).body if h.kind in _DECODED else None
        except BusSchemaError:
            return
        hello = full if isinstance(full, AgentHello) else None
        topic = str(sample.key_expr)
        if (owner := key_source(topic)) and h.source != owner:
            return  # not who it says it is: nobody counts it (the recorder quarantines it)
        with self.lock:
            if self.keep_unflushed:
                self.unflushed.setdefault(h.source, deque()).append(
                    (h.seq, topic, data, time.time_ns()))
            self.events += 1
            self.by_kind[h.kind] += 1
            self.observed_from[h.source] += 1
            self.seen.add((h.source, h.kind))
            if isinstance(hello, AgentHello):
                self.hellos[h.source] = hello
                self._match.clear()
            if h.kind != Clock.KIND:
                self.data_events += 1
                if h.kind != AgentHello.KIND:
                    for a in self._receivers(topic, h.source):
                        self.expected.setdefault(a, Counter())[h.source] += 1
            # Requests still open: asked by an agent, closed by the coordinator's forward
            # of the answer or by a time-out that decided (a re-request keeps it open).
            # The close may arrive before the request it closes (a small event from
            # another source overtakes a large one), so closes are remembered too.
            if isinstance(full, HelpRequest) and h.source != "coordinator":
                if full.request_id not in self.closed:
                    self.pending.add(full.request_id)
            elif (isinstance(full, HelpResponse) and h.source == "coordinator") or \
                    (isinstance(full, HelpTimeout) and full.outcome != "rerequest"):
                self.pending.discard(full.request_id)
                self.closed.add(full.request_id)

    def on_sync(self, sample: zenoh.Sample) -> None:
        try:
            env = decode(sample.payload.to_bytes())
        except BusSchemaError:
            return
        if isinstance(env.body, AgentSync):
            with self.lock:
                self.syncs[env.source] = env.body

    def on_flushed(self, sample: zenoh.Sample) -> None:
        try:
            env = decode(sample.payload.to_bytes())
        except BusSchemaError:
            return
        if isinstance(env.body, RecorderFlushed) and env.source == RECORDER_ID:
            with self.lock:
                if env.seq == 0:  # a recorder (re)started and listens
                    self.recorder_starts += 1
                    self.recorder_acks = 0
                else:
                    self.recorder_acks += 1
                if not self.prune:
                    return
                for src, upto in env.body.next_seq.items():
                    q = self.unflushed.get(src)
                    while q and q[0][0] < upto:
                        q.popleft()

    def take_unflushed(self) -> list[tuple[str, bytes, int]]:
        """The events kept since the recorder's last word, in order of arrival per
        source (they stay kept until a recorder acknowledges them)."""
        with self.lock:
            return [(k, d, t) for q in self.unflushed.values() for _, k, d, t in q]

    def quiescent(self, agents: list[str], tick_ns: int, rnd: int) -> bool:
        """Every agent has run the round marked `tick_ns` (it waited for everything the
        marker promised it), and the launcher has seen everything each published."""
        with self.lock:
            for a in agents:
                s = self.syncs.get(a)
                if (s is None or s.tick_ns != tick_ns or s.round != rnd
                        or self.observed_from[a] < s.published):
                    return False
            return True

    def waiting_for(self, agents: list[str], tick_ns: int, rnd: int) -> str:
        """Why `quiescent` is False, one phrase per agent (for a log line)."""
        out = []
        with self.lock:
            for a in agents:
                s = self.syncs.get(a)
                if s is None:
                    out.append(f"{a}: no sync yet")
                elif s.tick_ns != tick_ns or s.round != rnd:
                    out.append(f"{a}: at {s.tick_ns} ns round {s.round}")
                elif self.observed_from[a] < s.published:
                    out.append(f"{a}: {s.published - self.observed_from[a]} of its events "
                               "not seen yet")
        return "; ".join(out)

    def seen_from(self, source: str) -> int:
        with self.lock:
            return self.observed_from[source]

    def expectations(self, agents: list[str]) -> dict[str, dict[str, int]]:
        """What the next marker promises each agent: every event seen so far that it
        subscribes to (hellos and clocks aside)."""
        with self.lock:
            return {a: dict(self.expected[a]) for a in agents if a in self.expected}

    def every_tick(self, agents: list[str]) -> bool:
        """Whether some agent still needs every tick (before any sync: its hello says)."""
        with self.lock:
            for a in agents:
                s = self.syncs.get(a)
                if s.wants_ticks if s is not None else self.hellos[a].wants_clock:
                    return True
            return False

    def next_timer(self, agents: list[str]) -> int | None:
        with self.lock:
            dues = [s.next_timer_ns for a in agents if (s := self.syncs.get(a)) is not None
                    and s.next_timer_ns >= 0]
        return min(dues) if dues else None

    def on_liveliness(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        if len(parts) == 4:
            with self.lock:
                if sample.kind == zenoh.SampleKind.PUT:
                    self.alive.add(parts[2])
                else:
                    self.alive.discard(parts[2])


def _first_argv(child: Child, restart_flag: str) -> list[str]:
    """The command line the launcher first gave `child`: without what restarts added
    (which begins with `restart_flag`)."""
    argv = child.argv
    return argv[:argv.index(restart_flag)] if restart_flag in argv else list(argv)


def _wait_exit(children: list[Child], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(c.poll() is None for c in children):
        time.sleep(0.02)


def default_session_id(scenario: str, seed: int) -> str:
    """Scenario, seed, time and a random suffix: two sessions started in the same second
    on one router must not share an id (they would hear each other's events)."""
    import secrets

    return f"{scenario}-{seed}-{time.strftime('%Y%m%dT%H%M%S')}-{secrets.token_hex(3)}"


class Launcher:
    def __init__(self, scenario: Scenario, seed: int, out_dir: Path, session_id: str,
                 router: str | None = None, console: Console | None = None,
                 start_timeout_s: float = 30.0, live_view: list[str] | None = None,
                 secure: bool = False, zenoh_config: Path | None = None,
                 restart_budget: int | None = None,
                 placement: dict[str, list[str]] | None = None) -> None:
        self.scenario = scenario
        self.seed = seed
        self.out_dir = out_dir
        self.session = session_id
        self.router = router
        self.console = console or Console(stderr=True)
        self.start_timeout_s = start_timeout_s
        self.children: list[Child] = []
        self.watch = _Watch()
        self.sim_ns = 0
        """The clock's latest tick (kept for the summary of an interrupted session)."""
        self.live_view = live_view
        """Extra arguments of a `jisa view --live` child (e.g. ["--url", URL] or
        ["-o", FILE]); None: no live viewer."""
        self.secure = secure
        self.zenoh_config = zenoh_config
        """A user's Zenoh file for the hub and (through ZENOH_CONFIG) every child."""
        self.hub = ""
        """The endpoint the session's own bus listens on (once `run` has chosen it)."""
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
        # Clients of the hub's router (or of the user's): no peer-to-peer link bypasses
        # it, so the access rules see everything and a delivery is all or nothing.
        return ["--mode", "client", "--connect", self.router or hub]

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
                hub = f"tcp/127.0.0.1:{free_port()}"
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
            return self._run(z, hub, t0, mcap_path, logs)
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
                *(["--lockstep"] if self.scenario.lockstep else []), *self._child_bus_args(hub)),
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

    def _dead(self) -> list[Child]:
        return [c for c in self.children if c.poll() is not None]

    def _cannot_restart(self, dead: Child) -> str | None:
        if dead.name == RECORDER_ID and self._recorder_error():
            return dead.describe_death()  # it stopped writing (a full disk): no use
        kind = next((a.kind for a in self.scenario.agents if a.agent_id == dead.name), "")
        if kind in NOT_REBUILT:
            # What the person clicked is no recorded input of it: it cannot be rebuilt.
            head, _, tail = dead.describe_death().partition("\n")
            return f"{head.rstrip(':')} (a {kind} supervisor is not restarted: its " \
                "person's actions are not inputs it could be rebuilt from)" + \
                (f":\n{tail}" if tail else "")
        done = len(self.restarts.get(dead.name, []))
        if dead.name in {RECORDER_ID, *(a.agent_id for a in self.scenario.agents)} and \
                self.scenario.lockstep and done < self.restart_budget:
            return None
        if not (self.restart_budget and done >= self.restart_budget):
            return dead.describe_death()
        head, _, tail = dead.describe_death().partition("\n")
        return f"{head.rstrip(':')} (restart budget of {self.restart_budget} spent)" + \
            (f":\n{tail}" if tail else "")

    def _restart(self, dead: list[Child], marker_ns: int, rnd: int, port: OutputPort
                 ) -> str | None:
        """Restart the agents whose processes died in the round marked `marker_ns`, or
        say why the session ends instead. Once the others are idle in this round and the
        dead processes' last events have landed, each new process is told what the
        launcher saw (`ResumePoint`) and rebuilds from the recording (DESIGN.md rule 8);
        the round goes on when they report in."""
        names = [a.agent_id for a in self.scenario.agents]
        down: dict[str, Child] = {}
        said = time.monotonic()
        while True:
            for c in dead:
                if (why := self._cannot_restart(c)) is not None:
                    return why
                down[c.name] = c
            # Not waited for: the dead, and the ones still rebuilding from an earlier
            # restart (one may wait for a recording only a restarted recorder will write).
            with self.watch.lock:
                up = [a for a in names if a not in down and a in self.watch.syncs]
            if self.watch.quiescent(up, marker_ns, rnd):
                break
            if time.monotonic() - said > 10:
                said = time.monotonic()
                log.warning("restarting %s: waiting for %s", ", ".join(down),
                            self.watch.waiting_for(up, marker_ns, rnd))
            time.sleep(0.001)
            dead = [c for c in self._dead() if c.name not in down]
        seen = {n: self.watch.seen_from(n) for n in down}
        since = time.monotonic()
        while time.monotonic() - since < SETTLE_S:  # what was in flight when they died
            time.sleep(0.01)
            now = {n: self.watch.seen_from(n) for n in down}
            if now != seen:
                seen, since = now, time.monotonic()
        # The recorder first: the agents rebuild from what it writes.
        for name, c in sorted(down.items(), key=lambda nc: nc[0] != RECORDER_ID):
            why = self._start_again(c, seen[name], marker_ns, rnd, port)
            if why is not None:
                return why
        return None

    def _start_again(self, dead: Child, seen: int, marker_ns: int, rnd: int,
                     port: OutputPort) -> str | None:
        name = dead.name
        attempt = len(self.restarts.get(name, [])) + 1
        reason = dead.describe_death().splitlines()[0].rstrip(":")
        if name == RECORDER_ID:
            return self._restart_recorder(dead, attempt, reason, marker_ns, port)
        if seen == 0:
            return f"{reason} before its first event: nothing to rebuild from"
        point = ResumePoint(self.mcap_path, seen, self.watch.expectations([name]).get(name, {}),
                            marker_ns, rnd, attempt=attempt)
        where = dead.log_path.with_name(f"{name}.resume-{attempt}.json")
        try:
            where.write_text(json.dumps(point.to_json(), indent=2))
        except OSError as exc:
            return f"{reason}; cannot restart it: cannot write {where}: {exc.strerror or exc}"
        port.emit(AgentRestarted(name, attempt, self.restart_budget, reason, seen), marker_ns)
        self.restarts.setdefault(name, []).append(
            {"attempt": attempt, "at_sim_s": marker_ns / 1e9, "reason": reason,
             "from_seq": seen})
        new = Child(name, [*_first_argv(dead, "--resume"), "--resume", str(where)],
                    dead.log_path.with_name(f"{name}.restart-{attempt}.log"), env=dead.env)
        self.children[self.children.index(dead)] = new
        self.agent_children[self.agent_children.index(dead)] = new
        with self.watch.lock:
            # The dead process's last sync must not pass for the new one's: the round
            # waits until the new process has rebuilt and says where it is.
            self.watch.syncs.pop(name, None)
        log.warning("%s: restarting it (%d of %d); it rebuilds from the recording and goes "
                    "on from output %d", reason, attempt, self.restart_budget, seen)
        new.start()
        return None

    def _recorder_error(self) -> str:
        """Why the recorder stopped writing, as it said in its statistics ("" if not)."""
        try:
            stats = json.loads((self.out_dir / "recorder-stats.json").read_text())
        except (OSError, ValueError):
            return ""
        return str(stats.get("error", "")) if isinstance(stats, dict) else ""

    def _restart_recorder(self, dead: Child, attempt: int, reason: str, marker_ns: int,
                          port: OutputPort) -> str | None:
        """A new recorder writes `session.mcap` again: the dead one's file (moved aside,
        with those of earlier restarts) first, then the events the launcher kept that it
        had not flushed (`recorder.continuation`). The session is idle meanwhile. One
        that dies before it has carried the recording on is tried again (each try counts
        against the budget); the file moved aside stays the recording until one has."""
        while True:
            why, died = self._try_recorder(dead, attempt, reason, marker_ns, port)
            if why is None:
                return None
            self.restarts.setdefault(RECORDER_ID, []).append(
                {"attempt": attempt, "at_sim_s": marker_ns / 1e9, "reason": reason,
                 "failed": why.splitlines()[0]})
            if not died or attempt >= self.restart_budget:
                return f"{reason}; the restarted recorder failed: {why}"
            dead = next(c for c in self.children if c.name == RECORDER_ID)
            attempt, reason = attempt + 1, why.splitlines()[0].rstrip(":")

    def _try_recorder(self, dead: Child, attempt: int, reason: str, marker_ns: int,
                      port: OutputPort) -> tuple[str | None, bool]:
        """None, or why the new recorder did not carry the recording on and whether it
        died (rather than said nothing in time)."""
        logs = dead.log_path.parent
        aside = logs / f"session.recorder-{attempt}.mcap"
        backfill = logs / f"recorder.backfill-{attempt}.msgpack"
        try:
            if self.mcap_path.exists():
                self.mcap_path.replace(aside)
        except OSError as exc:
            return f"cannot move {self.mcap_path} aside: {exc.strerror or exc}", False
        self.recordings_aside.append(aside)
        self.backfills.append(backfill)
        carried = [a for p in self.recordings_aside if p.exists()
                   for a in ("--previous", str(p))]
        new = Child(RECORDER_ID, [*_first_argv(dead, "--previous"), *carried, "--backfill",
                                  str(backfill)],
                    dead.log_path.with_name(f"{RECORDER_ID}.restart-{attempt}.log"),
                    env=dead.env)
        self.children[self.children.index(dead)] = new
        with self.watch.lock:
            starts = self.watch.recorder_starts
            self.watch.prune = False
        new.start()
        # Once it listens, what it lacks is what was kept until then; once it has
        # carried the old file and that on (its next word), the session goes on.
        kept = 0
        why = self._wait_recorder(new, lambda w: w.recorder_starts > starts)
        if why is None:
            try:
                kept = write_backfill(backfill, self.watch.take_unflushed())
            except OSError as exc:
                why = f"cannot write {backfill}: {exc.strerror or exc}"
        if why is None:
            why = self._wait_recorder(new, lambda w: w.recorder_acks > 0)
        if why is None:
            with self.watch.lock:
                self.watch.prune = True  # taken on: its next word lets go of what it holds
        if why is not None:
            # It never carried the recording on: the file moved aside is the recording.
            died = new.poll() is not None
            stop_all([new], timeout_s=5.0)
            with contextlib.suppress(OSError):
                aside.replace(self.mcap_path)
            self.recordings_aside.remove(aside)
            return why, died
        self.restarts.setdefault(RECORDER_ID, []).append(
            {"attempt": attempt, "at_sim_s": marker_ns / 1e9, "reason": reason,
             "backfilled": kept})
        log.warning("%s: restarted it (%d of %d); it carried the recording on, with %d "
                    "events it had not flushed", reason, attempt, self.restart_budget, kept)
        port.emit(AgentRestarted(RECORDER_ID, attempt, self.restart_budget, reason, 0),
                  marker_ns)
        return None, False

    def _wait_recorder(self, new: Child, ready: Callable[[_Watch], bool]) -> str | None:
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            with self.watch.lock:
                if ready(self.watch):
                    return None
            if new.poll() is not None:
                return new.describe_death()
            time.sleep(0.005)
        return f"no word from it after {self.start_timeout_s:.0f} s"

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
