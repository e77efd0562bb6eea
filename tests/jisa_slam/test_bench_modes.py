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
