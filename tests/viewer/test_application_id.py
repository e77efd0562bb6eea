"""One application id per layout, read back from the .rrd (the viewer remembers one
blueprint per application id): puzzle agents only, SLAM agents only, both, neither. The
recording id stays the session. The live view holds its events until it knows the
layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bus_schema import Envelope
from bus_schema.events import AgentHello, SessionStart
from bus_schema.slam import SlamPose
from viewer import live
from viewer.rrd import convert_events


def _hello(agent: str, kind: str) -> Envelope:
    return Envelope("sess1", agent, 0, 0, AgentHello(agent, kind, {}, 0, "v"))


def _read_ids(rrd: Path) -> tuple[str, str, set[str]]:
    import rerun.chunk as rc

    reader = rc.RrdReader(rrd)
    [recording] = reader.recordings()
    return (recording.application_id, recording.recording_id,
            {b.application_id for b in reader.blueprints()})


LAYOUTS = {
    "jisa-puzzle": [("coordinator", "coordinator"), ("puzzle1", "puzzle"),
                    ("supervisor", "sim-supervisor")],
    "jisa-slam": [("world", "world"), ("robot", "robot"), ("arhmd", "arhmd"),
                  ("coordinator", "slam-coordinator")],
    "jisa-full": [("world", "world"), ("robot", "robot"), ("puzzle1", "puzzle"),
                  ("coordinator", "coordinator")],
    "jisa-log": [("load", "load"), ("echo", "echo")],
}


@pytest.mark.parametrize("app_id", list(LAYOUTS))
def test_each_layout_has_its_application_id(app_id: str, tmp_path: Path) -> None:
    rrd = tmp_path / "s.rrd"
    convert_events([_hello(a, k) for a, k in LAYOUTS[app_id]], rrd)
    assert _read_ids(rrd) == (app_id, "sess1", {app_id})


def test_slam_events_without_hellos_make_a_slam_layout(tmp_path: Path) -> None:
    rrd = tmp_path / "s.rrd"
    pose = SlamPose(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), np.eye(3), 10.0, True)
    convert_events([_hello("puzzle1", "puzzle"), Envelope("sess1", "robot", 0, 1, pose)], rrd)
    assert _read_ids(rrd)[0] == "jisa-full"


def test_an_explicit_application_id_wins(tmp_path: Path) -> None:
    rrd = tmp_path / "s.rrd"
    convert_events([_hello("puzzle1", "puzzle")], rrd, application_id="mine")
    assert _read_ids(rrd)[0] == "mine"


def test_live_holds_events_until_session_start_names_the_kinds() -> None:
    p = live._Pending()
    p.add(_hello("robot", "robot"), 0.0)
    assert not p.ready(1.0)
    start = SessionStart("full", 0, ("robot", "puzzle1"), {
        "agent_kinds": {"robot": "robot", "puzzle1": "puzzle"}})
    p.add(Envelope("sess1", "coordinator", 0, 0, start), 1.5)
    assert p.ready(1.5) and p.layout.application_id() == "jisa-full"
    assert len(p.events) == 2  # both projected once the stream exists


def test_a_late_live_viewer_decides_from_what_it_sees() -> None:
    p = live._Pending()
    pose = SlamPose(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), np.eye(3), 10.0, True)
    p.add(Envelope("sess1", "robot", 5, 100, pose), 10.0)
    assert not p.ready(10.0 + live.SETTLE_S / 2)
    assert p.ready(10.0 + live.SETTLE_S) and p.layout.application_id() == "jisa-slam"
    q = live._Pending()
    q.add(_hello("load", "load"), 0.0)
    assert not q.ready(live.WAIT_S / 2) and q.ready(live.WAIT_S)
    assert q.layout.application_id() == "jisa-log"
