"""Recordings the export tests share: a short JISA SLAM session run in process and written
to MCAP as the recorder writes it."""

from __future__ import annotations

from pathlib import Path

from bus_schema import Envelope
from recorder.mcap_store import McapStore


def slam_recording(path: Path, session: str = "slamfox", sim_seconds: float = 30.0
                   ) -> list[Envelope]:
    """The in-process JISA SLAM scenario (seed 2) recorded to `path`; its events."""
    from coordinator.session.inprocess import run_in_process
    from coordinator.session.slam_scenarios import slam_scenario

    events = run_in_process(slam_scenario("jisa", sim_seconds=sim_seconds), 2,
                            session=session).events
    with open(path, "wb") as f:
        store = McapStore(f)
        for i, e in enumerate(events):
            store.write_envelope(e, i)
        store.finish()
    return events
