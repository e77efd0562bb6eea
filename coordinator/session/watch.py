"""What the launcher sees of the bus: progress figures, the lockstep bookkeeping
(each agent's subscriptions, the deliveries it is owed, what it published, its latest
`agent.sync`), the requests still open, who is alive, and a copy of every event the
recorder has not yet said is on disk (for a restarted recorder)."""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field

import zenoh

from agents.runtime.intake import key_source
from bus_schema import BusSchemaError, decode, decode_header
from bus_schema.events import (
    UNCOUNTED_KINDS,
    AgentHeartbeat,
    AgentHello,
    AgentSync,
    Clock,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    RecorderFlushed,
)
from recorder.node import RECORDER_ID

_DECODED = frozenset({AgentHello.KIND, HelpRequest.KIND, HelpResponse.KIND, HelpTimeout.KIND})
_NOT_ROUND_WORK = frozenset({Clock.KIND, AgentHeartbeat.KIND})
"""Kinds that do not make a lockstep round produce something: the clock itself, and
heartbeats, which wall time places (one landing in a round made the launcher run one
more, so two runs of one seed recorded different clocks and answers)."""


@dataclass
class BusWatch:
    """What the launcher sees of the bus: progress figures, and for lockstep the
    subscriptions of every agent (from its `agent.hello`), the deliveries each agent is
    owed, what each agent published, and its latest `agent.sync`."""

    events: int = 0
    data_events: int = 0
    """Events a lockstep round produced: all but clocks and heartbeats."""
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
                self.data_events += h.kind not in _NOT_ROUND_WORK
                if h.kind not in UNCOUNTED_KINDS:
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
