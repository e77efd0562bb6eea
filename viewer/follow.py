"""Following a running session on the bus: the subscription every live viewer shares
(`jisa view --live` to Rerun, and to Foxglove).

A subscriber on `jisa/<session>/**` puts each sample in an inbox; the caller's thread
decodes them in arrival order and hands each event to `on_event` (what does not decode
is skipped: a live viewer shows what it can), and calls `on_idle` whenever nothing has
arrived for `IDLE_S`. A liveliness token under the viewer's id says it is there (the
launcher waits for it before it starts the agents, so its viewer misses nothing).

SIGINT and SIGTERM end the following: the subscriber is undeclared first, so a busy
session cannot keep the viewer running, then what is already in the inbox is handed on
(a file sink keeps every event that reached it)."""

from __future__ import annotations

import logging
import queue
import signal
import threading
from collections.abc import Callable
from types import FrameType

import zenoh

from agents.runtime.bus import BusConfig, liveliness_key, open_session
from bus_schema import BusSchemaError, Envelope, decode, session_selector

log = logging.getLogger(__name__)

IDLE_S = 0.1
"""How long the inbox stays empty before `on_idle` is called."""


def follow(session: str, bus: BusConfig, on_event: Callable[[Envelope], None],
           on_idle: Callable[[], None] = lambda: None, viewer_id: str = "viewer") -> None:
    """Hand every event of `session` to `on_event` as it arrives, until SIGINT or
    SIGTERM; the handlers this installs are restored on return."""
    inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    stop = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        inbox.put(sample.payload.to_bytes())

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()  # no logging here: see agents.runtime.logs

    def hand_on(data: bytes) -> None:
        try:
            env = decode(data)
        except BusSchemaError as exc:
            log.debug("not shown (it does not decode): %s", exc)
            return
        on_event(env)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    z = open_session(bus)
    sub = z.declare_subscriber(session_selector(session), on_sample)
    token = z.liveliness().declare_token(liveliness_key(session, viewer_id))
    try:
        while not stop.is_set():
            try:
                data = inbox.get(timeout=IDLE_S)
            except queue.Empty:
                on_idle()
                continue
            hand_on(data)
        sub.undeclare()  # nothing more arrives; what has arrived is handed on
        while True:
            try:
                data = inbox.get_nowait()
            except queue.Empty:
                break
            hand_on(data)
    finally:
        token.undeclare()
        z.close()  # (undeclares the subscriber if the loop did not get to it)
        for s, h in previous.items():
            signal.signal(s, h)
