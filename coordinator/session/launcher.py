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
import shutil
import threading
import time
from collections import Counter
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
from agents.runtime.ports import OutputPort
from agents.runtime.reducer import agent_seed
from agents.runtime.version import code_version
from bus_schema import BusSchemaError, decode, decode_header, key_expr, session_selector
from bus_schema.events import (
    AgentHello,
    AgentSync,
    Clock,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    SessionEnd,
    SessionStart,
)
from coordinator.session.bus_access import running_agents, write_bus_files
from coordinator.session.lockstep import next_tick
from coordinator.session.plan import Scenario
from coordinator.session.processes import Child, cli_command, free_port, open_hub, stop_all

LAUNCHER_ID = "launcher"
MAX_ROUNDS = 100_000  # rounds of one tick: far below the 1 ms between ticks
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
        with self.lock:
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
                 secure: bool = False, zenoh_config: Path | None = None) -> None:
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

    def _child_bus_args(self, hub: str) -> list[str]:
        if self.router:
            return ["--mode", "client", "--connect", self.router]
        if self.secure:  # clients of the hub's router: no peer-to-peer link bypasses it
            return ["--mode", "client", "--connect", hub]
        return ["--connect", hub]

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
        mcap_path = self.out_dir / "session.mcap"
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
            if self.secure:
                return BusConfig(mode="router", listen=(hub,), config_file=user_file,
                                 overlays=(str(self.bus_files["hub"]),))
            return BusConfig(listen=(hub,), config_file=user_file)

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
        recorder = Child(RECORDER_ID, cli_command(
            "record", "--session", self.session, "--out", str(mcap_path),
            "--metadata", str(meta_path), "--stats", str(self.out_dir / "recorder-stats.json"),
            *self._child_bus_args(hub)), logs / "recorder.log", env=self._child_env(RECORDER_ID))
        agents = [
            Child(a.agent_id, cli_command(
                "agent", a.kind, "--id", a.agent_id, "--session", self.session,
                "--seed", str(agent_seed(self.seed, a.agent_id)),
                "--config", json.dumps(a.config),
                *(["--lockstep"] if self.scenario.lockstep else []), *self._child_bus_args(hub)),
                logs / f"{a.agent_id}.log", env=self._child_env(a.agent_id))
            for a in self.scenario.agents
        ]
        self.children = [recorder, *agents]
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
                    try:
                        drive = (self._drive_lockstep if self.scenario.lockstep
                                 else self._drive_clock)
                        ok, reason, sim_ns = drive(port, display)
                    except KeyboardInterrupt:
                        # The session ends where the clock was, not at time 0.
                        ok, reason, sim_ns = False, "interrupted (SIGINT/SIGTERM)", self.sim_ns

                port.emit(SessionEnd(reason=reason, ok=ok), sim_ns)
                display.update(self._table(sim_ns / 1e9, reason))
                # Agents stop by themselves on session.end; signals only for stragglers
                # (a signal that lands while a process finalises kills it outright).
                _wait_exit(agents, 10.0)
                stop_all(agents)
                stop_all([c for c in self.children if c.name == VIEWER_ID], timeout_s=30.0)
                stop_all([recorder], timeout_s=30.0)
        finally:
            stop_all(self.children, timeout_s=5.0)
            port.close()
            sub.undeclare()
            sync_sub.undeclare()
            live.undeclare()
            z.close()
        for c in agents:
            if ok and not c.stopped_by_us:
                ok, reason = False, c.describe_death()
            elif c.exit_code not in (0, None) and c.stopped_by_us and ok:
                ok, reason = False, f"{c.name} did not stop cleanly: {c.describe_death()}"
        summary = self._summary(ok, reason, mcap_path, sim_ns, time.monotonic() - t0)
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

    def _dead_child(self) -> str | None:
        for c in self.children:
            if c.poll() is not None:
                return c.describe_death()
        return None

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
                    dead = self._dead_child()
                    if dead is not None:
                        return False, dead, sim_ns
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
        extra: dict[str, Any] = {}
        if self.scenario.summarize is not None and raw is not None:
            try:
                extra = self.scenario.summarize(envelopes(raw))
            except Exception as exc:  # a summary must not lose the session's other figures
                extra = {"summary_error": f"{type(exc).__name__}: {exc}"}
        # A session whose recording holds invalid (quarantined) or lost events is not ok.
        problems = recording_problems(raw, rec_stats)
        if ok and problems:
            ok, reason = False, "; ".join(problems)
        return {
            **extra,
            "session": self.session, "scenario": self.scenario.name, "seed": self.seed,
            "ok": ok, "reason": reason, "mcap": str(mcap_path), "mcap_complete": complete,
            "recording_problems": problems,
            "sim_seconds": sim_ns / 1e9, "wall_seconds": round(wall_s, 3),
            "agents": {c.name: {"exit_code": c.exit_code} for c in self.children},
            "recorder": rec_stats, "events_by_kind": dict(sorted(by_kind.items())),
            "requests_open_at_end": sorted(self.watch.pending),
            "events_recorded": sum(by_kind.values()),
        }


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
        raise LaunchError(f"cannot write {path}: {exc.strerror or exc} (the session "
                          f"ended: {summary.get('reason')}; the recording is "
                          f"{path.parent / 'session.mcap'})") from None
