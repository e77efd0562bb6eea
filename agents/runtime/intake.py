"""Bounded intake of a node shell (docs/architecture.md, "Bounded intake"): the inbox
between Zenoh's threads and the shell's thread, and the limit on the shell's own
decode-stage `error` events.

The inbox holds two lanes in one arrival order. Messages on a key of a *known* source
(the clock source, an agent whose liveliness token is on the session, a source the
reducer subscribes by name, one that has sent a valid message, one a lockstep marker
expects) take the known lane: when it is full the Zenoh callback waits for room, which
with congestion control BLOCK holds back the publisher; nothing is dropped, so a
lockstep round is never starved of an input it was promised. Messages of any other
source take the stranger lane: when it is full they are dropped unread and counted.
A message over the size limit is refused by its length, before it is copied.

The key's source segment is a claim, not a proof (Zenoh does not authenticate
publishers): the lanes bound memory and keep junk from crowding out the session's own
traffic; they do not stop a publisher that forges a known agent's keys (its junk is
then held back, not dropped).
"""

from __future__ import annotations

import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from bus_schema.events import Error


def key_source(key: str) -> str:
    """The source segment of `jisa/<session>/<source>/<stream>` ("" if there is none)."""
    parts = key.split("/", 3)
    return parts[2] if len(parts) == 4 else ""


@dataclass
class Refusals:
    """Inputs of one source that never reached the shell thread."""

    dropped: int = 0
    """Stranger-lane drops (the lane was full)."""
    oversized: int = 0
    last_size: int = 0
    key: str = ""


class Inbox:
    """A FIFO of `(key, bytes)` with a known lane that blocks and a stranger lane that
    drops; `put` (the shell's own items, e.g. the console's wake-ups) bypasses both."""

    def __init__(self, known_messages: int, known_bytes: int, stranger_messages: int,
                 stranger_bytes: int, wait_s: float) -> None:
        self.known_messages, self.known_bytes = known_messages, known_bytes
        self.stranger_messages, self.stranger_bytes = stranger_messages, stranger_bytes
        self.wait_s = wait_s
        self._items: deque[tuple[str, bytes, bool | None]] = deque()
        self._cond = threading.Condition()
        self._closed = False
        self.held = [0, 0]  # messages, bytes in the known lane
        self.strangers = [0, 0]  # messages, bytes in the stranger lane
        self.peak_bytes = 0
        self.waits = 0
        """How many times a callback had to wait for room in the known lane."""
        self.overflows = 0
        """Known-lane messages taken in over the limit after waiting `wait_s` in vain."""
        self._refusals: dict[str, Refusals] = {}

    # ------------------------------------------------------------ Zenoh threads

    def offer(self, key: str, size: int, load: Callable[[], bytes], known: bool,
              max_bytes: int) -> str:
        """Take a message in if the policy allows; `load` copies it out of the transport
        and runs only then. Returns "queued", "dropped" (stranger lane full), "refused"
        (over `max_bytes`) or "closed"."""
        with self._cond:
            if self._closed:
                return "closed"
            if size > max_bytes:
                r = self._refusals.setdefault(key_source(key), Refusals(key=key))
                r.oversized += 1
                r.last_size, r.key = size, key
                return "refused"
            if known:
                deadline = None
                while not self._closed and self.held[0] and (
                        self.held[0] >= self.known_messages
                        or self.held[1] + size > self.known_bytes):
                    now = time.monotonic()
                    if deadline is None:
                        deadline = now + self.wait_s
                        self.waits += 1
                    if now >= deadline:
                        self.overflows += 1
                        break
                    self._cond.wait(deadline - now)
                if self._closed:
                    return "closed"
                lane = self.held
            else:
                lane = self.strangers
                if lane[0] and (lane[0] >= self.stranger_messages
                                or lane[1] + size > self.stranger_bytes):
                    r = self._refusals.setdefault(key_source(key), Refusals(key=key))
                    r.dropped += 1
                    r.key = key
                    return "dropped"
            lane[0] += 1
            lane[1] += size
            self.peak_bytes = max(self.peak_bytes, self.held[1] + self.strangers[1])
            self._items.append((key, load(), known))
            self._cond.notify_all()
            return "queued"

    # ------------------------------------------------------------ the shell thread

    def put(self, item: tuple[str, bytes]) -> None:
        with self._cond:
            self._items.append((item[0], item[1], None))
            self._cond.notify_all()

    def get(self, timeout: float | None = None) -> tuple[str, bytes]:
        with self._cond:
            if not self._items and timeout != 0:
                self._cond.wait_for(lambda: bool(self._items), timeout)
            if not self._items:
                raise queue.Empty
            key, data, known = self._items.popleft()
            if known is not None:
                lane = self.held if known else self.strangers
                lane[0] -= 1
                lane[1] -= len(data)
                self._cond.notify_all()
            return key, data

    def get_nowait(self) -> tuple[str, bytes]:
        return self.get(0)

    def qsize(self) -> int:
        return len(self._items)

    def empty(self) -> bool:
        return not self._items

    def take_refusals(self) -> dict[str, Refusals]:
        with self._cond:
            out, self._refusals = self._refusals, {}
            return out

    def close(self) -> None:
        """Stop taking messages in and release every waiting callback."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()


@dataclass
class _Pending:
    last_ns: int
    count: int = 0
    error: Error | None = None


class ErrorLimiter:
    """At most one decode-stage `error` event per source and error type per `interval_s`
    of wall time (0: no limit). The first rejection is published at once; the ones
    after it within the interval are counted, and the next event (the next rejection
    after the interval, or a summary once the interval has passed) says how many it
    stands for. (Per error type too, so that a flood of one kind of junk does not hide
    the reason of another, e.g. messages refused for their size.) These are shell
    outputs: replay does not compare them, so reading the clock here keeps the
    reducers' outputs deterministic."""

    def __init__(self, interval_s: float, clock: Callable[[], int] = time.monotonic_ns
                 ) -> None:
        self.interval_ns = int(interval_s * 1e9)
        self.clock = clock
        self._by_source: dict[tuple[str, str], _Pending] = {}
        self.suppressed = 0
        """Rejections not yet published (counted in a later event)."""

    def offer(self, source: str, error: Error, count: int = 1) -> Error | None:
        """The event to publish now for `count` rejections like `error`, or None."""
        now = self.clock()
        slot = (source, error.error_type)
        p = self._by_source.get(slot)
        if p is None or self.interval_ns <= 0 or now - p.last_ns >= self.interval_ns:
            held = p.count if p is not None else 0
            self._by_source[slot] = _Pending(now)
            self.suppressed -= held
            return _summarise(source, error, held + count)
        p.count += count
        p.error = error
        self.suppressed += count
        return None

    def due(self, everything: bool = False) -> list[Error]:
        """Summaries of the sources whose interval has passed (all of them at the end)."""
        if not self.suppressed:
            return []
        now = self.clock()
        out = []
        for slot, p in self._by_source.items():
            if p.count and p.error is not None and (
                    everything or now - p.last_ns >= self.interval_ns):
                out.append(_summarise(slot[0], p.error, p.count))
                self.suppressed -= p.count
                self._by_source[slot] = _Pending(now)
        return out


def _summarise(source: str, error: Error, count: int) -> Error:
    if count == 1:
        return error
    return Error(
        stage=error.stage, error_type=error.error_type,
        reason=f"{error.reason} (and {count - 1} more rejected from {source!r} for the same "
               "cause since the previous such error event: at most one a second is "
               "published per source and cause)",
        rejected_key=error.rejected_key, rejected_id=error.rejected_id)


__all__ = ["ErrorLimiter", "Inbox", "Refusals", "key_source"]
