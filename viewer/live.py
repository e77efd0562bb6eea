"""Live projection: follow a session on the bus (`viewer.follow`) and project every event onto
Rerun as it arrives — streamed to a running viewer (`--url`), to a viewer this process
spawns (`--spawn`), and/or to an .rrd file. The same projectors as `jisa view`; the
blueprint is re-sent whenever a new puzzle or SLAM agent appears.

The application id names the layout (`ViewState.application_id`), and a Rerun stream
gets it when it is made, so the events are held until the layout is known: at
`session.start` (which names every agent's kind; a viewer the launcher starts is
subscribed before it), or, for a viewer that joins a running session, `SETTLE_S` after
the first puzzle or SLAM event, and at the latest `WAIT_S` after the first event."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import rerun as rr

from agents.runtime.bus import BusConfig
from bus_schema import Envelope
from bus_schema.events import SessionStart
from bus_schema.puzzle import PuzzleClusters, PuzzleTask
from viewer.follow import follow
from viewer.projection import blueprint, note_layout, project_one
from viewer.state import PROJECTORS, ViewState

log = logging.getLogger(__name__)

SETTLE_S = 2.0
"""A late viewer's wait, after the first puzzle or SLAM event, for the others."""
WAIT_S = 10.0
"""The longest wait for `session.start`, from the first event."""


class _Pending:
    """Events held until the layout, and so the application id, is known."""

    def __init__(self) -> None:
        self.events: list[Envelope] = []
        self.layout = ViewState()
        self.started = False
        self.first: float | None = None
        self.first_domain: float | None = None

    def add(self, env: Envelope, now: float) -> None:
        note_layout(self.layout, env)
        if type(env.body) in PROJECTORS:
            self.events.append(env)
        self.started |= isinstance(env.body, SessionStart)
        self.first = now if self.first is None else self.first
        if self.first_domain is None and (self.layout.slam or isinstance(
                env.body, PuzzleTask | PuzzleClusters)):
            self.first_domain = now

    def ready(self, now: float) -> bool:
        return self.started or (
            self.first_domain is not None and now - self.first_domain >= SETTLE_S) or (
            self.first is not None and now - self.first >= WAIT_S)


def run_live(session: str, bus: BusConfig, out: Path | None = None, url: str | None = None,
             spawn: bool = False, viewer_id: str = "viewer",
             application_id: str | None = None) -> int:
    """Project session `session` live; returns how many events were projected.
    `application_id` overrides the layout's."""

    def open_stream(app_id: str) -> rr.RecordingStream:
        rec = rr.RecordingStream(app_id, recording_id=session)
        sinks: list[object] = []
        if out is not None:
            sinks.append(rr.FileSink(str(out)))
        if url is not None:
            sinks.append(rr.GrpcSink(url))
        if sinks:
            rec.set_sinks(*sinks)  # type: ignore[arg-type]
        if spawn:
            rec.spawn()
        log.info("projecting session %s as %s to %s", session, app_id, ", ".join(
            [*([str(out)] if out is not None else []), *([url] if url else []),
             *(["a spawned viewer"] if spawn else [])]) or "no sink")
        return rec

    rec = open_stream(application_id) if application_id else None
    pending = _Pending()
    st = ViewState()
    shown: tuple[object, ...] = ()
    n = 0

    def show(stream: rr.RecordingStream, env: Envelope) -> None:
        nonlocal n, shown
        project_one(stream, st, env, n)
        n += 1
        layout = (tuple(st.puzzles), tuple(sorted(set(st.agents.values()))), st.slam)
        if layout != shown:
            shown = layout
            stream.send_blueprint(blueprint(st))

    def release() -> rr.RecordingStream:
        stream = open_stream(pending.layout.application_id())
        for env in pending.events:
            show(stream, env)
        pending.events.clear()
        return stream

    def on_event(env: Envelope) -> None:
        nonlocal rec
        if rec is None:
            pending.add(env, time.monotonic())
            if pending.ready(time.monotonic()):
                rec = release()
        elif type(env.body) in PROJECTORS:
            show(rec, env)

    def on_idle() -> None:
        nonlocal rec
        if rec is None and pending.ready(time.monotonic()):
            rec = release()

    try:
        follow(session, bus, on_event, on_idle, viewer_id)
    finally:
        if rec is None:
            rec = release()
        rec.flush()
        rec.disconnect()
    return n
