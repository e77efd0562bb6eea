"""The viewer on a SLAM session: the global map, the robot's pose track, N_eff with its
threshold and the text log of requests, read back from the .rrd, with the SLAM
layout's application id and the track, in metres, over the map the transform places."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bus_schema import Envelope
from bus_schema.slam import SlamPose, SlamTrajectory
from coordinator.session.inprocess import run_in_process
from coordinator.session.slam_scenarios import slam_scenario
from recorder.mcap_store import McapStore
from viewer.rrd import convert

from .test_rrd import verified_reader
from .test_slam_projection import _decode, _read_back

pytestmark = pytest.mark.integration


def test_slam_session_to_rrd(tmp_path: Path) -> None:
    sc = slam_scenario("jisa", sim_seconds=40.0)
    events = run_in_process(sc, 2, session="slamview").events
    # the robot's result as it publishes it when it finishes (not within 40 s)
    last = events[-1]
    poses = np.array([e.body.pose for e in events if isinstance(e.body, SlamPose)])
    events.append(Envelope(last.session, "robot", 1 << 20, last.stamp_ns, SlamTrajectory(
        np.arange(len(poses), dtype=np.int64), poses)))
    mcap = tmp_path / "slam.mcap"
    with open(mcap, "wb") as f:
        store = McapStore(f)
        for i, e in enumerate(events):
            store.write_envelope(e, i)
        store.finish()
    rrd = tmp_path / "slam.rrd"
    assert convert(mcap, rrd) == len(events)
    reader = verified_reader(rrd)
    [recording] = reader.recordings()
    assert (recording.application_id, recording.recording_id) == ("jisa-slam", "slamview")
    assert {b.application_id for b in reader.blueprints()} == {"jisa-slam"}
    store_ = reader.store(store=recording)
    paths = set(store_.schema().entity_paths())
    assert {"/slam/world", "/slam/world/map/global", "/slam/world/map/robot",
            "/slam/world/robot/trajectory", "/slam/world/robot/pose",
            "/slam/world/robot/particles", "/slam/world/robot/result",
            "/slam/world/truth/trajectory", "/slam/world/headset",
            "/slam/n_eff", "/log"} <= paths
    # every estimate lies on the global map, as its transform and image shape place it
    comps = _read_back(rrd)
    image = comps["/slam/world/map/global"]
    (x0, y0, _), (d, _, _) = image["Transform3D:translation"][0], image["Transform3D:scale"][0]
    rows, cols = _decode(image).shape
    xy = poses[:, :2]
    assert ((xy[:, 0] > x0) & (xy[:, 0] < x0 + cols * d)).all()
    assert ((xy[:, 1] > y0) & (xy[:, 1] < y0 + rows * d)).all()
    [last] = comps["/slam/world/robot/pose"]["Points2D:positions"]
    np.testing.assert_allclose(last, poses[-1, :2], rtol=1e-5)
    kinds = {e.kind for e in events}
    if "help.request" in kinds:
        assert "/slam/n_eff_threshold" in paths or not any(
            e.kind == "help.request" and getattr(e.body, "task", "") == "pose_estimation"
            for e in events)
    assert "sim_time" in store_.summary()


def test_full_session_to_rrd(tmp_path: Path) -> None:
    """Puzzles and SLAM in one session: the full layout's application id, and both
    kinds of view in the one blueprint."""
    from coordinator.session.scenarios import full_scenario
    from tests.jisa_puzzle.helpers import SMALL
    from viewer.rrd import convert_events

    events = run_in_process(full_scenario(SMALL), 1, session="fullview").events
    rrd = tmp_path / "full.rrd"
    convert_events(events, rrd)
    reader = verified_reader(rrd)
    [recording] = reader.recordings()
    assert (recording.application_id, recording.recording_id) == ("jisa-full", "fullview")
    assert {b.application_id for b in reader.blueprints()} == {"jisa-full"}
    paths = set(reader.store(store=recording).schema().entity_paths())
    assert {"/slam/world/map/global", "/slam/world/robot/pose", "/puzzle/puzzle1/assembly",
            "/log"} <= paths
