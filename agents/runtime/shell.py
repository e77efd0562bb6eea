"""The node shell (DESIGN.md rule 2): everything between Zenoh and a reducer, nothing
more.

It opens the session, subscribes the reducer's inputs and the session clock, then
declares a liveliness token (it says "listening"), decodes and validates every input,
calls `step`, stamps and publishes the outputs, turns `timer.set` outputs into
`timer.fired` inputs when the clock reaches them, sends heartbeats with the state
digest, and on SIGTERM/SIGINT finishes cleanly: the inputs already received are
processed, `agent.bye` closes the causes log, the session is closed. A rejected input is
published as an `error` event; the reducer state is untouched and the process keeps
running.

Intake is bounded (`intake.py`, docs/architecture.md "Bounded intake"): a message over
`max_message_bytes` is refused by its length, the inbox holds a limited number of
messages and bytes (the session's known sources wait for room, others are dropped), and
the decode-stage `error` events are limited to one a second per source and cause, each
saying how many rejections it stands for.
"""

from __future__ import annotations

import logging
import queue
import signal
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

import zenoh

from bus_schema import (
    DEFAULT_MAX_MESSAGE_BYTES,
    BusSchemaError,
    Envelope,
    MessageTooLarge,
    decode,
    decode_header,
    key_expr,
)
from bus_schema.codec import head_bytes
from bus_schema.events import (
    UNCOUNTED_KINDS,
    AgentBye,
    AgentHeartbeat,
    AgentHello,
    AgentSync,
    Clock,
    Error,
    SessionEnd,
    TimerCancel,
    TimerFired,
    TimerSet,
)

from .bus import BusConfig, liveliness_key, open_session, wait_for_recorder, wait_matched
from .intake import ErrorLimiter, Inbox, key_source
from .ports import OutputPort
from .reducer import Reducer
from .resume import History, ResumePoint, is_marker, shortfall
from .timers import TimerTable
from .version import code_version

log = logging.getLogger(__name__)

@dataclass
class ShellConfig:
    session: str
    agent_id: str
    seed: int
    config: Mapping[str, Any] = field(default_factory=dict)
    bus: BusConfig = field(default_factory=BusConfig)
    heartbeat_s: float = 1.0
    wait_for_recorder_s: float = 10.0
    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
    """Larger inputs are refused by their length, unread. In lockstep sessions keep it at
    least the codec's default: the clock source counts what that admits."""
    lockstep: bool = False
    clock_source: str = "launcher"
    inbox_messages: int = 1024
    """Capacity of the inbox's lane for the session's known sources, in messages..."""
    inbox_bytes: int = 64 << 20
    """... and in bytes; when full, the Zenoh callback waits for room (back-pressure)."""
    inbox_wait_s: float = 2.0
    """How long a known source's message waits for room before it is taken in over the
    limit (counted in `overflows`). Well under Zenoh's 5 s after which a publisher
    blocked by congestion control closes its link."""
    stranger_messages: int = 256
    """Capacity of the lane for sources not known to the session, in messages..."""
    stranger_bytes: int = 16 << 20
    """... and in bytes; when full, their messages are dropped unread and counted."""
    error_interval_s: float = 1.0
    """At most one decode-stage `error` event per source and cause per this many wall
    seconds (0: one per rejection)."""
    resume: ResumePoint | None = None
    """A restart (lockstep sessions): rebuild from the recording first (`resume.py`)."""
    read_history: Callable[[ResumePoint, Sequence[str]], History] | None = None
    """Reads the agent's history for `resume` given its input keys (the entrypoint's:
    the shell itself opens no file)."""


class NodeShell:
    def __init__(self, reducer: Reducer[Any], cfg: ShellConfig) -> None:
        self.reducer = reducer
        self.cfg = cfg
        self.state: Any = None
        self.timers = TimerTable()
        self.now_ns = 0
        self.inputs_consumed = 0
        self.rejected = 0
        self._inbox = Inbox(cfg.inbox_messages, cfg.inbox_bytes, cfg.stranger_messages,
                            cfg.stranger_bytes, cfg.inbox_wait_s)
        self.errors = ErrorLimiter(cfg.error_interval_s)
        self.known: set[str] = {cfg.clock_source}
        """Sources whose messages are never dropped (they wait for room instead): the
        clock source, agents alive on the session, sources the reducer subscribes by
        name, any that sent a valid message, any a lockstep marker expects."""
        self.dropped = 0
        self.refused = 0
        self._dropped_counts: dict[str, int] = {}
        self._dropped_lock = threading.Lock()
        self._stop = threading.Event()
        self._z: zenoh.Session | None = None
        self.port: OutputPort | None = None
        self.sync_port: OutputPort | None = None
        self.received = 0
        self.counts: dict[str, int] = {}
        """Per source, how many events (other than clocks and hellos) have arrived: a
        round marker says how many it expects, since a small marker can overtake a
        large event on the wire."""
        self._pending_marker: Envelope | None = None
        self._buffer: list[Envelope] = []
        self._round: tuple[int, int] = (-1, -1)
        self._synced: tuple[int, int, int, int] | None = None
        self._rebuilding = False
        self._waiting_since: tuple[tuple[str, int], float] | None = None
        self._rebuilt_from: set[tuple[str, int]] = set()
        """After a rebuild, the inputs it read from the recording: a live copy of one is a
        duplicate."""

    # ------------------------------------------------------------ lifecycle

    def request_stop(self, *_: object) -> None:
        self._stop.set()

    _handlers_wanted = False

    def install_signal_handlers(self) -> None:
        def handler(signum: int, frame: FrameType | None) -> None:
            self.request_stop()  # no logging here: see agents.runtime.logs

        self._handlers_wanted = True
        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)

    def reducer_keys(self) -> list[str]:
        cfg = self.cfg
        return list(self.reducer.subscriptions(cfg.session, cfg.agent_id, cfg.config))

    def input_keys(self) -> list[str]:
        """The reducer's subscriptions plus what the shell itself listens to: the session
        clock, and the clock source's `session.end` (a stop request that does not depend
        on signals reaching the process)."""
        cfg = self.cfg
        return [*self.reducer_keys(), key_expr(cfg.session, "*", Clock.STREAM),
                key_expr(cfg.session, cfg.clock_source, SessionEnd.STREAM)]

    def start(self, port: OutputPort, sync_port: OutputPort) -> None:
        """Build the reducer state and say hello (shared by `run` and in-process runs)."""
        cfg = self.cfg
        self.port, self.sync_port = port, sync_port
        self.state = self.reducer.init(cfg.agent_id, cfg.config, cfg.seed)
        port.emit(
            AgentHello(
                agent_id=cfg.agent_id,
                agent_kind=self.reducer.kind,
                config=dict(cfg.config),
                seed=cfg.seed,
                code_version=code_version(),
                inputs=tuple(self.reducer_keys()),
                wants_clock=self.reducer.wants_clock,
                lockstep=cfg.lockstep,
            ),
            self.now_ns,
        )

    def rebuild(self, port: OutputPort, sync_port: OutputPort, point: ResumePoint,
                history: History) -> None:
        """The state of the process this one replaces (DESIGN.md rule 8): its recorded
        inputs and round markers fed through the lockstep logic in stamp order (the
        order of arrival never mattered there), its recorded outputs checked and not
        published again (`OutputPort.replay`). Raises `ResumeError` if they differ."""
        port.replay(history.own, point.published)
        self._rebuilding = True
        try:
            self.start(port, sync_port)
            clock_source = self.cfg.clock_source
            for env in history.in_feed_order():
                if env.session != self.cfg.session:
                    continue  # refused live (`handle`), so not fed here either
                self.known.add(env.source)
                if is_marker(env, clock_source):
                    assert isinstance(env.body, Clock)
                    self.known.update(env.body.expect.get(self.cfg.agent_id, {}))
                    self.run_round(env)
                elif not isinstance(env.body, Clock):
                    self._buffer.append(env)
            port.end_replay()
        finally:
            self._rebuilding = False
        # Everything in the recording was received (the messages the recorder could not
        # keep included); a live copy of any of it is dropped below as a duplicate.
        self.counts = history.counts()
        self.received = sum(self.counts.values())
        self._rebuilt_from = {e.id for e in history.inputs}
        self._synced = None

    def finish(self, reason: str = "stopped") -> None:
        assert self.port is not None
        self.flush_buffer()
        self.take_refusals()
        for error in self.errors.due(everything=True):
            self.port.emit(error, self.now_ns)
        self.port.emit(self._bye(reason), self.now_ns)

    def run(self) -> None:
        cfg = self.cfg
        self._z = z = open_session(cfg.bus)
        if self._handlers_wanted:
            # After opening Zenoh: its runtime may install signal handlers of its own,
            # and the ones installed last are the ones that run.
            self.install_signal_handlers()
        port = OutputPort(z, cfg.session, cfg.agent_id)
        sync_port = OutputPort(z, cfg.session, cfg.agent_id, prefix="jisa-ctl")
        subs = []
        alive = None
        token = None
        try:
            for key in self.input_keys():
                if "*" not in (src := key_source(key)):
                    self.known.add(src)
            alive = z.liveliness().declare_subscriber(
                liveliness_key(cfg.session, "*"), self._on_alive, history=True)
            for key in self.input_keys():
                subs.append(z.declare_subscriber(key, self._on_sample))
            # The token says "listening", so it goes out after the subscriptions: the
            # launcher starts the clock when it sees every token, and a token declared
            # first let the first tick reach the hub before the agent's subscription.
            token = z.liveliness().declare_token(liveliness_key(cfg.session, cfg.agent_id))
            if not wait_for_recorder(z, cfg.session, cfg.wait_for_recorder_s):
                log.warning("no recorder on session %s after %.0f s; going on unrecorded",
                            cfg.session, cfg.wait_for_recorder_s)
            if cfg.resume is not None and cfg.read_history is not None:
                # Subscribed first: whatever is published from now on arrives live.
                t0 = time.monotonic()
                history = cfg.read_history(cfg.resume, self.input_keys())
                self.rebuild(port, sync_port, cfg.resume, history)
                log.info("%s rebuilt from %d recorded inputs in %.2f s; going on from "
                         "output seq %d", cfg.agent_id, len(history.inputs),
                         time.monotonic() - t0, cfg.resume.published)
                # The clock source waits for this sync: it must not go out unheard.
                wait_matched(sync_port.publisher(AgentSync.STREAM), cfg.wait_for_recorder_s)
                self.report_sync()
            else:
                self.start(port, sync_port)
            log.info("%s (%s) joined session %s%s; inputs: %s", cfg.agent_id,
                     self.reducer.kind, cfg.session, " in lockstep" if cfg.lockstep else "",
                     ", ".join(self.reducer_keys()) or "none")
            self._loop()
            self.finish()
            log.info("left session %s: %d inputs consumed, %d outputs published, %d "
                     "rejected", cfg.session, self.inputs_consumed, port.published,
                     self.rejected)
        finally:
            self._inbox.close()  # release callbacks waiting for room
            for sub in subs:
                sub.undeclare()
            if alive is not None:
                alive.undeclare()
            port.close()
            sync_port.close()
            if token is not None:
                token.undeclare()
            z.close()

    def _bye(self, reason: str) -> AgentBye:
        assert self.port is not None
        return AgentBye(
            reason=reason,
            state_digest=self.reducer.digest(self.state),
            inputs_consumed=self.inputs_consumed,
            outputs_published=self.port.published + 1,
            rejected=self.rejected,
            cpu_s=round(time.process_time(), 3),
        )

    # ------------------------------------------------------------ input path

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on a Zenoh thread: admit (or wait, drop, refuse) by the key and the
        # length alone; decoding is the shell thread's.
        payload = sample.payload
        self.offer(str(sample.key_expr), len(payload), payload.to_bytes)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.known.add(key_source(str(sample.key_expr)))

    def offer(self, key: str, size: int, load: Callable[[], bytes]) -> str:
        """The intake policy for one message of `size` bytes, `load` copying it out of
        the transport (see `Inbox.offer`); returns what became of it."""
        status = self._inbox.offer(key, size, load, key_source(key) in self.known,
                                   self.cfg.max_message_bytes)
        if status == "dropped" and self.cfg.lockstep:
            self._count_dropped(load())
        return status

    def _count_dropped(self, data: bytes) -> None:
        """A lockstep marker counts every well-formed event the clock source saw: one
        dropped unread still counts for its source, or the round would wait for it."""
        try:
            h = decode_header(head_bytes(data, self.cfg.max_message_bytes))
        except BusSchemaError:
            return
        if h.source != self.cfg.agent_id and h.kind not in UNCOUNTED_KINDS:
            with self._dropped_lock:
                self._dropped_counts[h.source] = self._dropped_counts.get(h.source, 0) + 1

    def take_refusals(self) -> bool:
        """Publish (rate-limited) what the intake dropped or refused, and count it.
        Returns whether a lockstep count changed."""
        assert self.port is not None
        for source, r in self._inbox.take_refusals().items():
            if r.dropped:
                self.dropped += r.dropped
                self.rejected += r.dropped
                self._reject(source, Error(
                    stage="decode", error_type="InboxFull", rejected_key=r.key,
                    reason="dropped unread: the inbox lane for sources not known to the "
                           "session was full"), r.dropped)
            if r.oversized:
                self.refused += r.oversized
                self.rejected += r.oversized
                self._reject(source, Error(
                    stage="decode", error_type=MessageTooLarge.__name__, rejected_key=r.key,
                    reason=f"{MessageTooLarge(r.last_size, self.cfg.max_message_bytes)}; "
                           "refused unread"), r.oversized)
        with self._dropped_lock:
            counted, self._dropped_counts = self._dropped_counts, {}
        for source, n in counted.items():
            self.counts[source] = self.counts.get(source, 0) + n
            self.received += n
        return bool(counted)

    def _reject(self, source: str, error: Error, count: int = 1) -> None:
        assert self.port is not None
        event = self.errors.offer(source, error, count)
        if event is not None:
            self.port.emit(event, self.now_ns)

    def _intake_reports(self) -> None:
        """The shell thread's share of the intake between two inputs."""
        assert self.port is not None
        before = self.port.published
        if self.take_refusals() and self.cfg.lockstep:
            self._maybe_run_round()
        for error in self.errors.due():
            self.port.emit(error, self.now_ns)
        if self.cfg.lockstep and self.port.published != before and self._inbox.empty():
            self.report_sync()

    def _loop(self) -> None:
        next_heartbeat = time.monotonic() + self.cfg.heartbeat_s
        while True:
            if self._stop.is_set():
                # What had arrived when the stop came is processed; nothing after it,
                # or a busy bus would keep the agent from ever stopping.
                log.debug("stopping: %d input(s) waiting are handled first",
                          self._inbox.qsize())
                self._inbox.close()
                for _ in range(self._inbox.qsize()):
                    self.handle(*self._inbox.get_nowait())
                return
            try:
                key, data = self._inbox.get(timeout=0.05)
            except queue.Empty:
                pass
            else:
                self.handle(key, data)
                if self.cfg.lockstep and self._inbox.empty():
                    self.report_sync()
            self._intake_reports()
            if time.monotonic() >= next_heartbeat:
                next_heartbeat += self.cfg.heartbeat_s
                self.heartbeat()
                self._say_what_the_round_waits_for()

    def _say_what_the_round_waits_for(self) -> None:
        """A round that has waited for its inputs for 10 s says which (a hang shows in
        the agent's log)."""
        marker = self._pending_marker
        if marker is None:
            self._waiting_since = None
            return
        if self._waiting_since is None or self._waiting_since[0] != marker.id:
            self._waiting_since = (marker.id, time.monotonic())
            return
        if time.monotonic() - self._waiting_since[1] < 10:
            return
        assert isinstance(marker.body, Clock)
        short = shortfall(marker.body.expect.get(self.cfg.agent_id, {}), self.counts)
        log.warning("round %d at %d ns still waits for %s", marker.body.round,
                    marker.stamp_ns, short)
        self._waiting_since = (marker.id, time.monotonic())

    def heartbeat(self) -> None:
        assert self.port is not None
        self.port.emit(
            AgentHeartbeat(
                state_digest=self.reducer.digest(self.state),
                inputs_consumed=self.inputs_consumed,
                outputs_published=self.port.published,
                rejected=self.rejected,
            ),
            self.now_ns,
        )

    def handle(self, key: str, data: bytes) -> None:
        """Decode, validate and feed one input; publish what comes out."""
        assert self.port is not None
        try:
            env = decode(data, self.cfg.max_message_bytes)
            if env.session != self.cfg.session:
                raise BusSchemaError(f"event of session {env.session!r} on this session's bus")
            if (owner := key_source(key)) and env.source != owner:
                # The key says who published (access control can make it unforgeable);
                # an envelope that names someone else is not believed.
                raise BusSchemaError(f"event from {env.source!r} published on "
                                     f"{owner!r}'s key {key}")
        except BusSchemaError as exc:
            log.debug("rejected an input on %s: %s", key, exc)
            self.rejected += 1
            self.received += 1
            self._count_undecodable(data)
            self._reject(key_source(key), Error(
                stage="decode", error_type=type(exc).__name__, reason=str(exc),
                rejected_key=key))
            return
        if (src := key_source(key)) and src not in self.known:
            self.known.add(src)  # it speaks the schema: from now on it waits, not drops
        if env.source == self.cfg.agent_id:
            return  # our own output echoed back by a wildcard subscription
        if env.id in self._rebuilt_from:
            return  # already taken in by the rebuild from the recording
        if isinstance(env.body, SessionEnd) and env.source == self.cfg.clock_source:
            log.debug("%s: session.end (%s), stopping", self.cfg.agent_id, env.body.reason)
            self.request_stop()  # the shell's own business: not fed to the reducer
            return
        is_clock = isinstance(env.body, Clock)
        if not is_clock:
            self.received += 1
            if not isinstance(env.body, AgentHello):
                self.counts[env.source] = self.counts.get(env.source, 0) + 1
        if self.cfg.lockstep:
            if is_clock and env.source == self.cfg.clock_source:
                assert isinstance(env.body, Clock)
                self.known.update(env.body.expect.get(self.cfg.agent_id, {}))
                self._pending_marker = env
            elif not is_clock:
                self._buffer.append(env)
            self._maybe_run_round()
            return
        self.now_ns = max(self.now_ns, env.stamp_ns)
        if not is_clock or self.reducer.wants_clock:
            self.feed(env)
        if is_clock:
            self.fire_due_timers()

    def _count_undecodable(self, data: bytes) -> None:
        """A rejected event still counts for its source, if its header says which."""
        try:
            h = decode_header(data, self.cfg.max_message_bytes)
        except BusSchemaError:
            return
        if h.source != self.cfg.agent_id and h.kind not in UNCOUNTED_KINDS:
            self.counts[h.source] = self.counts.get(h.source, 0) + 1

    # ------------------------------------------------------------ lockstep

    def _maybe_run_round(self) -> None:
        """Run the pending round once everything its marker promises has arrived."""
        marker = self._pending_marker
        if marker is None:
            return
        assert isinstance(marker.body, Clock)
        expected = marker.body.expect.get(self.cfg.agent_id, {})
        if any(self.counts.get(src, 0) < n for src, n in expected.items()):
            return
        self._pending_marker = None
        self.run_round(marker)

    def flush_buffer(self, before_ns: int | None = None) -> None:
        """Feed the buffered inputs stamped before `before_ns` in (stamp, source, seq)
        order: the deterministic order of one round. Inputs stamped at or after it were
        produced in the current round by agents that got the marker first; they wait
        for the next round, as they would have if they had arrived a little later."""
        if before_ns is None:
            batch, self._buffer = self._buffer, []
        else:
            batch = [e for e in self._buffer if e.stamp_ns < before_ns]
            self._buffer = [e for e in self._buffer if e.stamp_ns >= before_ns]
        batch.sort(key=lambda e: (e.stamp_ns, e.source, e.seq))
        for env in batch:
            self.now_ns = max(self.now_ns, env.stamp_ns)
            self.feed(env)

    def run_round(self, clock: Envelope) -> None:
        """Round r of tick t has the marker time t + r (ns): every output of the round is
        stamped with it, and the next round feeds exactly what is stamped before its own
        marker time."""
        assert isinstance(clock.body, Clock)
        self.now_ns = max(self.now_ns, clock.stamp_ns)
        self.flush_buffer(before_ns=clock.stamp_ns)
        if clock.body.round == 0:
            if self.reducer.wants_clock:
                self.feed(clock)
            self.fire_due_timers()
        self._round = (clock.stamp_ns, clock.body.round)
        self._synced = None
        self.report_sync()

    def report_sync(self) -> None:
        """Tell the clock source that this agent is idle, unless nothing changed since
        the last report."""
        assert self.port is not None and self.sync_port is not None
        if self._round[0] < 0 or self._rebuilding:
            return
        due = self.timers.next_due()
        state = (*self._round, self.received, self.port.published)
        if state == self._synced:
            return
        self._synced = state
        self.sync_port.emit(
            AgentSync(tick_ns=self._round[0], round=self._round[1],
                      published=self.port.published, counts=dict(self.counts),
                      next_timer_ns=-1 if due is None else due,
                      wants_ticks=self.wants_ticks()),
            self.now_ns,
        )

    def wants_ticks(self) -> bool:
        """A clock-driven reducer may say when it no longer needs every tick."""
        if not self.reducer.wants_clock:
            return False
        ask = getattr(self.reducer, "wants_ticks", None)
        return bool(ask(self.state)) if ask is not None else True

    def feed(self, env: Envelope) -> None:
        assert self.port is not None
        self.port.consumed(env.id)
        self.inputs_consumed += 1
        self.state, outputs = self.reducer.step(self.state, env)
        for body in outputs:
            if isinstance(body, TimerSet):
                self.timers.set(body.timer_id, body.due_ns, body.purpose)
            elif isinstance(body, TimerCancel):
                self.timers.cancel(body.timer_id)
            self.port.emit(body, self.now_ns)

    def fire_due_timers(self) -> None:
        assert self.port is not None
        for timer_id, due_ns, purpose in self.timers.due(self.now_ns):
            fired = self.port.emit(TimerFired(timer_id, due_ns, purpose), self.now_ns)
            self.feed(fired)


def run_agent(reducer: Reducer[Any], cfg: ShellConfig) -> None:
    """Run `reducer` under a node shell; a reducer may name a subclass of `NodeShell` that
    runs it (`shell = "module:Class"`, e.g. the console supervisor's web server)."""
    shell_cls: type[NodeShell] = NodeShell
    target = getattr(reducer, "shell", None)
    if isinstance(target, str):
        import importlib

        module, _, attr = target.partition(":")
        shell_cls = getattr(importlib.import_module(module), attr)
    shell = shell_cls(reducer, cfg)
    shell.install_signal_handlers()
    shell.run()
    # Done: a late stop request must not kill the interpreter while it finalises.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
