"""Deterministic replay (DESIGN.md rule 7): rebuild every agent's reducer from its
recorded `agent.hello`, feed it its recorded inputs in its recorded consumption order
(the `causes` of its outputs), and compare each output it produces with the recorded
one, byte for byte in canonical msgpack.

Theory of operation. An agent's outputs, in sequence order, partition its input log:
the causes of output k are the inputs it consumed after output k-1 and before output
k. Walking the outputs, replay feeds each output's causes to the reducer and queues
what the reducer emits; then, if output k is a reducer output, it must equal the next
queued one. Outputs the shell makes itself (`agent.hello`, `agent.heartbeat`,
`agent.bye`, `timer.fired`, decode `error`s) are not compared as bodies, but heartbeats
and `agent.bye` carry the state digest, which must match the replayed state at that
point: a checkpoint every second of the session.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from agents.runtime.catalog import AGENT_KINDS, make_reducer
from agents.runtime.version import code_version
from bus_schema import Envelope, EventId, canonical_bytes
from bus_schema.codec import unpackb
from bus_schema.events import AgentBye, AgentHeartbeat, AgentHello, Error, TimerFired

from .reader import DamageReport, Recording, read_undamaged

SHELL_KINDS = frozenset({AgentHello.KIND, AgentHeartbeat.KIND, AgentBye.KIND, TimerFired.KIND})


def is_shell_output(env: Envelope) -> bool:
    if env.kind in SHELL_KINDS:
        return True
    return isinstance(env.body, Error) and env.body.stage == "decode"


@dataclass
class Divergence:
    agent: str
    seq: int
    kind: str
    what: str
    fields: dict[str, tuple[str, str]] = field(default_factory=dict)
    """field -> (recorded, replayed), as short reprs."""

    def describe(self) -> str:
        lines = [f"{self.agent} output seq {self.seq} ({self.kind}): {self.what}"]
        for name, (rec, rep) in self.fields.items():
            lines.append(f"  {name}: recorded {rec}  replayed {rep}")
        return "\n".join(lines)


@dataclass
class AgentReplay:
    agent: str
    kind: str
    inputs_fed: int = 0
    outputs_compared: int = 0
    checkpoints: int = 0
    divergences: list[Divergence] = field(default_factory=list)
    recorded_cpu_s: float = 0.0
    replay_cpu_s: float = 0.0
    code_version: str = ""
    note: str = ""


@dataclass
class VerifyReport:
    agents: list[AgentReplay]
    skipped: dict[str, str]
    code_version_mismatch: dict[str, str]
    events: int
    session_wall_s: float
    unknown: list[str] = field(default_factory=list)
    """Agents asked for (`only`) that the recording does not hold."""
    sources: list[str] = field(default_factory=list)
    """Every source in the recording."""
    damage: DamageReport = field(default_factory=DamageReport)
    """What of the recording could not be read (replayed only with `allow_damaged`)."""

    @property
    def ok(self) -> bool:
        return all(not a.divergences for a in self.agents) and bool(self.agents)

    @property
    def divergences(self) -> list[Divergence]:
        return [d for a in self.agents for d in a.divergences]


def _short(value: Any, limit: int = 120) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def diff_fields(recorded: Envelope | Any, replayed: Any) -> dict[str, tuple[str, str]]:
    """Field-by-field differences of two bodies in their canonical wire form."""
    rec_body = recorded.body if isinstance(recorded, Envelope) else recorded
    a = unpackb(canonical_bytes(rec_body))
    b = unpackb(canonical_bytes(replayed))
    if a[0] != b[0]:
        return {"kind": (a[0], b[0])}
    out = {}
    for name in sorted(set(a[1]) | set(b[1])):
        if a[1].get(name) != b[1].get(name):
            out[name] = (_short(a[1].get(name)), _short(b[1].get(name)))
    return out


def replay_agent(hello: Envelope, outputs: Sequence[Envelope],
                 index: dict[EventId, Envelope], max_divergences: int = 5) -> AgentReplay:
    body = hello.body
    assert isinstance(body, AgentHello)
    rep = AgentReplay(agent=body.agent_id, kind=body.agent_kind, code_version=body.code_version)
    reducer = make_reducer(body.agent_kind)
    t0 = time.process_time()
    state = reducer.init(body.agent_id, body.config, body.seed)
    queued: deque[Any] = deque()

    def diverge(env: Envelope, what: str, fields: dict[str, tuple[str, str]] | None = None
                ) -> bool:
        rep.divergences.append(Divergence(rep.agent, env.seq, env.kind, what, fields or {}))
        return len(rep.divergences) >= max_divergences

    for env in outputs:
        for cause in env.causes:
            inp = index.get(cause)
            if inp is None:
                if diverge(env, f"its input {cause[0]}#{cause[1]} is not in the recording"):
                    return rep
                continue
            state, produced = reducer.step(state, inp)
            queued.extend(produced)
            rep.inputs_fed += 1
        if isinstance(env.body, AgentBye):
            rep.recorded_cpu_s = env.body.cpu_s
        if isinstance(env.body, AgentHeartbeat | AgentBye):
            rep.checkpoints += 1
            digest = reducer.digest(state)
            if digest != env.body.state_digest and diverge(
                    env, "state digest differs at this checkpoint",
                    {"state_digest": (env.body.state_digest, digest)}):
                return rep
        if is_shell_output(env):
            continue
        rep.outputs_compared += 1
        if not queued:
            if diverge(env, "recorded output that replay did not produce"):
                return rep
            continue
        mine = queued.popleft()
        if canonical_bytes(mine) != canonical_bytes(env.body) and diverge(
                env, "output differs", diff_fields(env, mine)):
            return rep
    if queued:
        last = outputs[-1] if outputs else hello
        if isinstance(last.body, AgentBye):
            diverge(last, f"replay produced {len(queued)} more outputs than were recorded, "
                    f"first {type(queued[0]).__name__}")
        else:
            # No agent.bye: the recording ends while the agent ran (its recorder was
            # killed, or the file was cut), so the rest of its last step's outputs were
            # never written. Nothing recorded to compare them with: not a divergence.
            rep.note = (f"the recording ends while it ran: {len(queued)} output(s) of its "
                        "last step are not in the file")
    rep.replay_cpu_s = time.process_time() - t0
    return rep


def verify_events(events: Iterable[Envelope], wall_span_s: float = 0.0,
                  only: set[str] | None = None, damaged: set[str] | None = None
                  ) -> VerifyReport:
    """Replay every agent of `events`. `damaged` (a damaged recording read anyway): the
    sources that lost events to the damage; those agents, and every agent that consumed
    an event the file lost, are not replayed (said in `skipped`), since their outputs
    cannot be checked."""
    events = list(events)
    index = {e.id: e for e in events}
    by_source: dict[str, list[Envelope]] = {}
    for e in events:
        by_source.setdefault(e.source, []).append(e)
    agents, skipped, mismatch = [], {}, {}
    current = code_version()
    unknown = sorted(only - set(by_source)) if only is not None else []
    for source, outs in sorted(by_source.items()):
        if only is not None and source not in only:
            continue
        outs.sort(key=lambda e: e.seq)
        hello = next((e for e in outs if isinstance(e.body, AgentHello)), None)
        if hello is None:
            skipped[source] = "no agent.hello (a source, not an agent)"
            continue
        assert isinstance(hello.body, AgentHello)
        if hello.body.agent_kind not in AGENT_KINDS:
            skipped[source] = f"kind {hello.body.agent_kind!r} has no reducer to replay"
            continue
        if not getattr(make_reducer(hello.body.agent_kind), "replayable", True):
            # Its outputs are a person's decisions: recorded facts, inputs to the others,
            # not something its inputs determine.
            skipped[source] = f"a {hello.body.agent_kind} agent: its outputs come from a person"
            continue
        if damaged is not None and source in damaged:
            skipped[source] = "some of its events are in the damaged part of the recording"
            continue
        if damaged is not None and any(c not in index for e in outs for c in e.causes):
            skipped[source] = "it consumed events that are in the damaged part of the recording"
            continue
        if hello.body.code_version != current:
            mismatch[source] = hello.body.code_version
        agents.append(replay_agent(hello, [e for e in outs if e.seq > hello.seq], index))
    return VerifyReport(agents, skipped, mismatch, len(events), wall_span_s, unknown,
                        sorted(by_source))


def verify_recording(rec: Recording, only: set[str] | None = None) -> VerifyReport:
    """Replay what of a recording could be read; the report carries its damage."""
    recs = rec.events
    span = (recs[-1].log_time_ns - recs[0].log_time_ns) / 1e9 if recs else 0.0
    report = verify_events([r.envelope for r in recs], span, only,
                           damaged_sources(rec.damage, {r.envelope.source for r in recs})
                           if rec.damage.damaged else None)
    report.damage = rec.damage
    return report


def damaged_sources(damage: DamageReport, sources: set[str]) -> set[str]:
    """The sources that lost events to the damage, from the lost channels' key
    expressions (`jisa/<session>/<source>/<stream>`); every source when the damage does
    not say which channels it cost."""
    topics = [t for c in damage.chunks for t in c.topics] + [u.topic for u in damage.unreadable]
    unknown = any(not c.topics for c in damage.chunks) or damage.unaccounted \
        or any(not t.startswith("jisa/") for t in topics)
    if unknown:
        return set(sources)
    return {t.split("/")[2] for t in topics if len(t.split("/")) >= 4}


def verify(path: str | Path, only: set[str] | None = None,
           allow_damaged: bool = False) -> VerifyReport:
    """Replay a recording. Raises `DamagedRecording` for a damaged one unless
    `allow_damaged` (then what is readable is replayed)."""
    return verify_recording(read_undamaged(path, allow_damaged), only)


def output_digests(events: Iterable[Envelope]) -> dict[str, str]:
    """Per agent, a digest of every reducer output in sequence order (canonical bytes,
    so independent of envelopes, sessions and wall times) and of its final state. Two
    runs with the same seed must give the same digests.

    An `error` names the envelope it rejected by key (with the session id) and sequence
    number (which heartbeats advance as wall time allows); the digest takes it as the
    key without the session and the envelope's place among its source's reducer
    outputs, which do repeat across runs."""
    import hashlib

    events = list(events)
    per: dict[str, list[Envelope]] = {}
    for e in events:
        per.setdefault(e.source, []).append(e)
    place: dict[EventId, int] = {}
    for evs in per.values():
        outputs = [e for e in sorted(evs, key=lambda e: e.seq) if not is_shell_output(e)]
        place.update((e.id, i) for i, e in enumerate(outputs))
    out = {}
    for source, evs in sorted(per.items()):
        if not any(isinstance(e.body, AgentHello) for e in evs):
            continue
        h = hashlib.sha256()
        for e in sorted(evs, key=lambda e: e.seq):
            if isinstance(e.body, AgentBye):
                h.update(e.body.state_digest.encode())
            elif is_shell_output(e):
                continue
            elif isinstance(e.body, Error):
                h.update(canonical_bytes(_portable_error(e.body, place)))
            else:
                h.update(canonical_bytes(e.body))
        out[source] = h.hexdigest()[:16]
    return out


def _portable_error(err: Error, place: dict[EventId, int]) -> Error:
    """`err` with its reference to the rejected envelope made run-independent."""
    key = err.rejected_key.split("/", 2)[-1] if err.rejected_key.startswith("jisa/") \
        else err.rejected_key
    ref = None
    if err.rejected_id is not None:
        rid = (str(err.rejected_id[0]), int(err.rejected_id[1]))
        ref = (rid[0], place.get(rid, -1))
    return replace(err, rejected_key=key, rejected_id=ref)
