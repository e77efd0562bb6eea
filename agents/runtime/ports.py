"""The output side of a node: stamping envelopes (per-source sequence numbers with no
gaps, logical time, wall time, causes) and publishing them reliably.

`causes` are the ids of the inputs consumed since this agent's previous output, in
consumption order (DESIGN.md rule 3): `consumed()` records an input, `emit()` attaches
the pending list to the next output and clears it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import zenoh

from bus_schema import Envelope, Event, EventId, encode, key_expr

from .bus import reliable_publisher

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
        env = self.stamp(body, stamp_ns)
        data = encode(env)
        if self._z is not None:
            self.publisher(body.STREAM).put(data)
        self.published += 1
        if self._on_emit is not None:
            self._on_emit(env, data)
        return env

    def close(self) -> None:
        for pub in self._publishers.values():
            pub.undeclare()
        self._publishers.clear()
