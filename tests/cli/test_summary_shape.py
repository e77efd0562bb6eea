"""summary.json has one shape in every scenario: the session's keys at the top level and
each application's figures in a block under its own name (docs/summary.md)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from rich.console import Console

from coordinator.session.launcher import Launcher
from coordinator.session.scenarios import SCENARIOS, get_scenario
from coordinator.session.summary import SESSION_KEYS, end_reason

GOLDEN = Path(__file__).resolve().parents[1] / "golden"

#: What each application's block always holds (a reader may count on these keys).
BLOCK_KEYS = {
    "puzzle": {"puzzles", "solved", "mean_direct", "mean_neighbor", "perfect",
               "supervisor_busy_s", "request_waits"},
    "slam": {"success", "robot_finished", "robot_map_f1", "global_map_f1",
             "robot_map_f1_mapped", "global_map_f1_mapped", "ate_rmse_m", "requests",
             "interventions"},
    "load": {"samples", "samples_total", "sample_bytes", "requests", "answered",
             "unanswered"},
}


def _applications(scenario: str) -> list[str]:
    """The applications a scenario runs, by its name (the full session runs both)."""
    return ["slam", "puzzle"] if scenario == "full" else [scenario.split("-")[0]]


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_summary_has_the_session_keys_and_its_blocks(
        tmp_path: Path, name: str) -> None:
    """The launcher's own summary of a finished recording (a golden one stands in for
    the session's: the folds read any recording), for every scenario."""
    sc = get_scenario(name)
    recording = GOLDEN / ("load-session.mcap" if name == "load" else "puzzle-session.mcap")
    shutil.copy(recording, tmp_path / "session.mcap")
    launcher = Launcher(sc, 0, tmp_path, "shape", console=Console(quiet=True))
    summary = launcher._summary(True, "completed", tmp_path / "session.mcap", 10**9, 1.0)
    apps = _applications(name)
    assert list(summary) == [*SESSION_KEYS, *apps]
    assert summary["applications"] == apps
    for app in apps:
        assert BLOCK_KEYS[app] <= set(summary[app]), (app, sorted(summary[app]))
        assert "summary_error" not in summary[app]
    json.dumps(summary)  # it is written as JSON
    # the clock ran out: the load's work is its duration; the others had work left
    assert summary["reason"] == ("done" if name == "load" else "time_limit")


def test_the_end_reasons_mean_the_same_in_every_scenario() -> None:
    load, puzzle = get_scenario("load"), get_scenario("puzzle")
    assert end_reason("completed", load) == "done"
    assert end_reason("completed", puzzle) == "time_limit"
    assert end_reason("done", puzzle) == "done"
    failure = "robot exited with code 1"
    assert end_reason(failure, load) == failure == end_reason(failure, puzzle)


def test_a_failing_fold_loses_only_its_own_block(tmp_path: Path) -> None:
    import dataclasses

    def broken(events: object) -> dict[str, object]:
        raise ValueError("no such figure")

    full = get_scenario("full")
    sc = dataclasses.replace(full, summarize={**full.summarize, "slam": broken})
    shutil.copy(GOLDEN / "puzzle-session.mcap", tmp_path / "session.mcap")
    summary = Launcher(sc, 0, tmp_path, "shape", console=Console(quiet=True))._summary(
        True, "done", tmp_path / "session.mcap", 10**9, 1.0)
    assert summary["slam"] == {"summary_error": "ValueError: no such figure"}
    assert summary["puzzle"]["solved"] == 2 and summary["ok"]
