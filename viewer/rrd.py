"""`jisa view`: a recording (MCAP) to a Rerun file with a saved blueprint."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import rerun as rr

from bus_schema import Envelope
from recorder.reader import read_undamaged

from .projection import blueprint, layout_of, project


def convert(mcap: str | Path, out: str | Path, application_id: str | None = None,
            allow_damaged: bool = False) -> int:
    """Write `out` (.rrd); returns how many events were projected. Raises
    `DamagedRecording` for a damaged recording unless `allow_damaged` (then what is
    readable is projected)."""
    return convert_events(read_undamaged(mcap, allow_damaged).envelopes, out,
                          application_id)


def convert_events(events: Sequence[Envelope], out: str | Path,
                   application_id: str | None = None) -> int:
    """Write the events to `out` (.rrd); returns how many were projected. The
    application id is the layout's (`ViewState.application_id`) unless given; the
    recording id is the session id."""
    events = list(events)
    session = events[0].session if events else "empty"
    layout = layout_of(events)
    rec = rr.RecordingStream(application_id or layout.application_id(), recording_id=session)
    rec.save(str(out), default_blueprint=blueprint(layout))
    project(events, rec)
    rec.flush()
    rec.disconnect()
    return len(events)
