"""Live projection: subscribe to a session on the bus and project every event onto
Rerun as it arrives — streamed to a running viewer (`--url`), to a viewer this process
spawns (`--spawn`), and/or to an .rrd file. The same projectors as `jisa view`; the
blueprint is re-sent whenever a new puzzle or SLAM agent appears."""

from __future__ import annotations

import queue
import signal
import threading
from pathlib import Path
from types import FrameType

import rerun as rr
import zenoh

from agents.runtime.bus import BusConfig, liveliness_key, open_session
from bus_schema import BusSchemaError, decode, session_selector
from viewer.projection import blueprint, project_one
from viewer.state import PROJECTORS, ViewState


def run_live(session: str, bus: BusConfig, out: Path | None = None, url: str | None = None,
             spawn: bool = False, viewer_id: str = "viewer") -> int:
    rec = rr.RecordingStream("jisa", recording_id=session)
    sinks: list[object] = []
    if out is not None:
        sinks.append(rr.FileSink(str(out)))
    if url is not None:
        sinks.append(rr.GrpcSink(url))
    if sinks:
        rec.set_sinks(*sinks)  # type: ignore[arg-type]
    if spawn:
        rec.spawn()
    inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    stop = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        inbox.put(sample.payload.to_bytes())

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    z = open_session(bus)
    sub = z.declare_subscriber(session_selector(session), on_sample)
    token = z.liveliness().declare_token(liveliness_key(session, viewer_id))
    st = ViewState()
    shown: tuple[tuple[str, ...], tuple[str, ...]] = ((), ())
    n = 0
    try:
        while not (stop.is_set() and inbox.empty()):
            try:
                data = inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                env = decode(data)
            except BusSchemaError:
                continue
            if type(env.body) in PROJECTORS:
                project_one(rec, st, env, n)
                n += 1
            layout = (tuple(st.puzzles), tuple(sorted(set(st.agents.values()))))
            if layout != shown:
                shown = layout
                rec.send_blueprint(blueprint(st))
    finally:
        token.undeclare()
        sub.undeclare()
        z.close()
        rec.flush()
        rec.disconnect()
    return n
