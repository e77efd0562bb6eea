"""The output side of a node: stamping envelopes (per-source sequence numbers with no
gaps, logical time, wall time, causes) and publishing them reliably.

`causes` are the ids of the inputs consumed since this agent's previous output, in
consumption order (DESIGN.md rule 3): `consumed()` records an input, `emit()` attaches
the pending list to the next output and clears it.

A restarted agent first rebuilds its state (`resume.py`); meanwhile its port `replay`s:
an output the dead process had already published is checked against the recorded one
and not published again.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

import zenoh

from bus_schema import Envelope, Event, EventId, canonical_bytes, encode, key_expr
from bus_schema.events import AgentHeartbeat, Error

from .bus import reliable_publisher
from .resume import ResumeError

__all__ = ["OutputPort", "reliable_publisher"]


class OutputPort:
    def __init__(
        self,
        z: zenoh.Session | None,
        session: str,
        source: str,
        on_emit: Callable[[Envelope, bytes], None] | None = None,
        prefix: str = "jisa",
    ) -> None:
        self._z = z
        self._prefix = prefix
        self.session = session
        self.source = source
        self.next_seq = 0
        self._pending: list[EventId] = []
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._on_emit = on_emit
        self.published = 0
        self._recorded: Mapping[int, Envelope] = {}
        self._replay_upto = 0

    def consumed(self, event_id: EventId) -> None:
        self._pending.append(event_id)

    def publisher(self, stream: str) -> zenoh.Publisher:
        pub = self._publishers.get(stream)
        if pub is None:
            assert self._z is not None
            key = key_expr(self.session, self.source, stream)
            if self._prefix != "jisa":
                key = self._prefix + key[len("jisa"):]
            pub = reliable_publisher(self._z, key)
            self._publishers[stream] = pub
        return pub

    def stamp(self, body: Event, stamp_ns: int) -> Envelope:
        env = Envelope(
            session=self.session,
            source=self.source,
            seq=self.next_seq,
            stamp_ns=stamp_ns,
            body=body,
            causes=tuple(self._pending),
            wall_ns=time.time_ns(),
        )
        self.next_seq += 1
        self._pending = []
        return env

    def emit(self, body: Event, stamp_ns: int) -> Envelope:
        if self.next_seq < self._replay_upto:
            self._skip_unrepeatable()
        if self.next_seq < self._replay_upto:
            env = self.stamp(body, stamp_ns)
            self._check(env)
            self.published += 1
            return env
        env = self.stamp(body, stamp_ns)
        data = encode(env)
        if self._z is not None:
            self.publisher(body.STREAM).put(data)
        self.published += 1
        if self._on_emit is not None:
            self._on_emit(env, data)
        return env

    # ------------------------------------------------------------ rebuilding

    def replay(self, recorded: Mapping[int, Envelope], upto: int) -> None:
        """Outputs before seq `upto` were published by the process this one replaces:
        `recorded` holds them by seq. Until then `emit` publishes nothing and raises
        `ResumeError` on an output that differs from the recorded one."""
        self._recorded, self._replay_upto = recorded, upto

    def end_replay(self) -> None:
        """The rebuild is done: it must have reached `upto` (only outputs it cannot
        repeat may remain, and are passed over); from here on outputs are published."""
        self._skip_unrepeatable()
        if self.next_seq < self._replay_upto:
            rec = self._recorded[self.next_seq]
            raise ResumeError(f"the rebuild ended before output seq {rec.seq} ({rec.kind}) of "
                              f"the {self._replay_upto} the dead process published")
        self._recorded, self._replay_upto = {}, 0

    def _skip_unrepeatable(self) -> None:
        """Pass over recorded outputs that wall time placed (heartbeats, the intake's
        rate-limited `error`s): the rebuild does not make them. Their causes are the
        first of the inputs consumed since."""
        while self.next_seq < self._replay_upto:
            rec = self._recorded[self.next_seq]
            if not (isinstance(rec.body, AgentHeartbeat)
                    or (isinstance(rec.body, Error) and rec.body.stage == "decode")):
                return
            n = len(rec.causes)
            if tuple(self._pending[:n]) != rec.causes:
                raise ResumeError(f"output seq {rec.seq} ({rec.kind}) of the dead process "
                                  "consumed inputs the rebuild did not")
            del self._pending[:n]
            self.next_seq += 1
            self.published += 1

    def _check(self, env: Envelope) -> None:
        rec = self._recorded[env.seq]
        if rec.kind == env.kind and rec.stamp_ns == env.stamp_ns and \
                rec.causes == env.causes and \
                canonical_bytes(rec.body) == canonical_bytes(env.body):
            return
        what = "kind" if rec.kind != env.kind else "stamp" if rec.stamp_ns != env.stamp_ns \
            else "causes" if rec.causes != env.causes else "body"
        raise ResumeError(f"the rebuild diverged at output seq {env.seq}: the {what} differs "
                          f"(recorded {rec.kind}, rebuilt {env.kind})")

    def close(self) -> None:
        for pub in self._publishers.values():
            pub.undeclare()
        self._publishers.clear()
