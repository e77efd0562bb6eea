"""The viewer on a SLAM session: the global map, the robot's pose track, N_eff with its
threshold and the text log of requests, read back from the .rrd."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from bus_schema import Envelope, decode_header, encode
from bus_schema.slam import SlamPose, SlamTrajectory
from coordinator.session.inprocess import run_in_process
from coordinator.session.slam_scenarios import slam_scenario
from recorder.mcap_store import McapStore
from viewer.rrd import convert

from .test_rrd import _rerun_cli

pytestmark = pytest.mark.integration


def test_slam_session_to_rrd(tmp_path: Path) -> None:
    import rerun.chunk as rc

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
            data = encode(e)
            store.write(e.key, decode_header(data), data, i)
        store.finish()
    rrd = tmp_path / "slam.rrd"
    assert convert(mcap, rrd) == len(events)
    ver = subprocess.run([_rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True,
                         text=True, timeout=120)
    assert ver.returncode == 0, ver.stdout + ver.stderr
    reader = rc.RrdReader(rrd)
    [recording] = reader.recordings()
    assert reader.blueprints()
    store_ = reader.store(store=recording)
    paths = set(store_.schema().entity_paths())
    assert {"/slam/map/global", "/slam/map/robot", "/slam/robot/trajectory",
            "/slam/robot/pose", "/slam/robot/particles", "/slam/robot/result",
            "/slam/n_eff", "/log"} <= paths
    kinds = {e.kind for e in events}
    if "help.request" in kinds:
        assert "/slam/n_eff_threshold" in paths or not any(
            e.kind == "help.request" and getattr(e.body, "task", "") == "pose_estimation"
            for e in events)
    assert "sim_time" in store_.summary()
