"""`jisa view`: a recording (MCAP) to a Rerun file with a saved blueprint."""

from __future__ import annotations

from pathlib import Path

import rerun as rr

from recorder.reader import iter_recorded

from .projection import blueprint, layout_of, project


def convert(mcap: str | Path, out: str | Path, application_id: str = "jisa") -> int:
    """Write `out` (.rrd); returns how many events were projected."""
    events = [r.envelope for r in iter_recorded(mcap)]
    session = events[0].session if events else "empty"
    rec = rr.RecordingStream(application_id, recording_id=session)
    rec.save(str(out), default_blueprint=blueprint(layout_of(events)))
    project(events, rec)
    rec.flush()
    rec.disconnect()
    return len(events)
