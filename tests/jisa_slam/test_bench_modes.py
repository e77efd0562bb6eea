"""`jisa bench slam --mode ...`: whole sessions side by side, and its bad input."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from coordinator.cli.app import app

runner = CliRunner()


def test_bench_slam_modes_runs_sessions_and_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "modes.json"
    result = runner.invoke(app, ["bench", "slam", "--mode", "autonomous", "--scenario",
                                 "arena", "--particles", "30", "--laser-ranges", "C",
                                 "--seeds", "1", "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "autonomous: success 1/1" in result.output
    assert "collaborative SLAM sessions" in result.output
    [row] = json.loads(out.read_text())
    assert row["mode"] == "autonomous" and row["set"] == "C30"
    assert row["requests"] == {} and 0.0 < row["robot_map_f1"] <= 1.0


def test_bench_slam_modes_rejects_bad_input() -> None:
    result = runner.invoke(app, ["bench", "slam", "--mode", "sometimes"])
    assert result.exit_code == 2
    result = runner.invoke(app, ["bench", "slam", "--mode", "jisa", "--laser-ranges", "Z"])
    assert result.exit_code == 2
    result = runner.invoke(app, ["bench", "slam", "--mode", "jisa", "--scenario", "moon"])
    assert result.exit_code == 2
    assert "--scenario: world must be arena or one of loop, corridors" in result.stderr


def test_a_session_benchmark_names_the_filter_its_robot_runs() -> None:
    """Result rows record the effective filter, not only what was overridden: a file
    written with the defaults still says which defaults."""
    from agents.robot.agent import RobotAgent
    from agents.robot.config import AGENT_OWN_FIELDS, SlamConfig
    from coordinator.session.slam_experiment import effective_filter

    default = effective_filter(None)
    assert default["weak_search"] == SlamConfig().weak_search
    assert not AGENT_OWN_FIELDS & set(default)
    off = effective_filter({"filter": {"weak_search": False, "particles": 5}})
    assert off["weak_search"] is False and "particles" not in off
    # What the row says is what the agent builds from the same config.
    robot = RobotAgent().init("robot", {
        "start": [0.0, 0.0, 0.0], "filter": {"weak_search": False},
        "geometry": {"x0": -5.0, "y0": -5.0, "delta": 0.05, "rows": 200, "cols": 200}}, 0)
    built = robot.slam.config.to_dict()
    assert {k: built[k] for k in off} == off
