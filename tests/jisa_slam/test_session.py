"""A collaborative SLAM session with real processes (world, robot, headset,
coordinator, simulated supervisor, recorder): requests stop what they should, the
recording holds every request, response, intervention and map delta, and it replays
without divergence."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner

from agents.grid.nav2 import read_map
from bus_schema.events import HelpRequest, HelpResponse, Intervention
from bus_schema.slam import SlamMapDelta, SlamTruth
from coordinator.cli.app import app
from coordinator.session.launcher import Launcher
from coordinator.session.slam_scenarios import slam_scenario
from recorder.reader import read_envelopes
from recorder.replay import verify
from recorder.slam_fold import map_layers

pytestmark = pytest.mark.integration


def test_slam_session_multi_process(tmp_path: Path) -> None:
    sc = slam_scenario(
        "jisa", particles=10,
        robot={"goals": [[8.5, 1.0], [20.0, 4.0], [8.5, 3.5]], "r_th": 1.01,
               "cooldown_updates": 4},
        supervisor={"tours": {"start": [[1.5, 0.6], [3.0, 0.6]],
                              "map_area": [[9.5, 4.0], [10.5, 4.0], [16.0, 4.0]]}},
        headset={"loss_p": 0.3}, sim_seconds=200.0)
    result = Launcher(sc, 5, tmp_path / "s", "slamtest", console=Console(quiet=True)).run()
    assert result.ok and result.summary["reason"] == "done", result.reason
    events = read_envelopes(tmp_path / "s" / "session.mcap")
    s = result.summary["slam"]
    for key in ("success", "robot_map_f1", "global_map_f1", "ate_rmse_m", "requests",
                "pose_changed_fraction", "interventions"):
        assert key in s, key
    assert {"sim_seconds", "wall_seconds"} <= set(result.summary)
    assert {"pose_estimation", "map_area", "hmd_relocalize"} <= set(s["requests"])
    assert s["robot_map_f1"] is not None and s["global_map_f1"] >= s["robot_map_f1"]
    asked = {e.body.request_id: e for e in events if isinstance(e.body, HelpRequest)
             and e.source != "coordinator"}
    offered = {e.body.request_id for e in events if isinstance(e.body, HelpRequest)
               and e.source == "coordinator"}
    answered = {e.body.request_id: e for e in events if isinstance(e.body, HelpResponse)
                and e.source == "coordinator"}
    assert set(asked) == offered == set(answered)
    kinds = Counter((e.source, e.kind) for e in events)
    for src in ("robot", "arhmd", "coordinator"):
        assert kinds[(src, SlamMapDelta.KIND)] > 0
    ivs = Counter(type(e.body.body).TYPE for e in events if isinstance(e.body, Intervention)
                  and e.source == "supervisor")
    assert ivs["headset.mapper"] >= 1 and ivs["map.set_cells"] >= 1
    truths = [(e.stamp_ns, e.body.robot) for e in events if isinstance(e.body, SlamTruth)]
    for rid, req in asked.items():
        t0, t1 = req.stamp_ns, answered[rid].stamp_ns
        if req.body.task == "pose_estimation":
            # the stop reaches the world within a tick; then nothing moves until answered
            held = [p for t, p in truths if t0 + 150_000_000 < t < t1]
            assert held and all(p == held[0] for p in held)
        if req.body.task == "hmd_relocalize":
            assert not any(e.source == "arhmd" and e.kind == SlamMapDelta.KIND
                           and t0 < e.stamp_ns < t1 for e in events)
    assert verify(tmp_path / "s" / "session.mcap").ok
    # `jisa inspect --out`: each layer's map as nav2 map_server's pair too, the same cells
    # as the recording's map deltas fold to.
    out = tmp_path / "inspect"
    res = CliRunner().invoke(app, ["inspect", str(tmp_path / "s" / "session.mcap"),
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    layers, _ = map_layers(events)
    assert {"robot", "headset", "global"} <= set(layers)
    for name, layer in layers.items():
        grid, geometry = read_map(out / f"map-{name}.yaml")
        assert geometry == layer.grid_geometry
        want = np.where(layer.grid >= 50, 100, np.where(layer.grid == 0, 0, -1))
        assert np.array_equal(grid, want), name
