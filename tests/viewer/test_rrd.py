"""`jisa view`: a real session's recording to a Rerun file that the `rerun` CLI verifies
and `rerun.chunk.RrdReader` reads back with the expected entities and a blueprint."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console

from coordinator.session.launcher import Launcher
from coordinator.session.processes import cli_command
from coordinator.session.puzzle_scenarios import puzzle_scenario
from tests.jisa_puzzle.helpers import SMALL

pytestmark = pytest.mark.integration


def _rerun_cli() -> str:
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


def verified_reader(rrd: Path) -> Any:
    """`rerun rrd verify` passes on the file; then its reader (`rerun.chunk.RrdReader`)."""
    import rerun.chunk as rc

    ver = subprocess.run([_rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True,
                         text=True, timeout=120)
    assert ver.returncode == 0, ver.stdout + ver.stderr
    return rc.RrdReader(rrd)


@pytest.fixture(scope="module")
def puzzle_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("viewer")
    sc = puzzle_scenario("jisa", SMALL, agent={"sc_policy": "entropy", "sc_threshold": 3.0})
    assert Launcher(sc, 1, out, "viewer1", console=Console(quiet=True)).run().ok
    return out / "session.mcap"


def test_view_writes_a_verified_rrd_with_blueprint(puzzle_recording: Path, tmp_path: Path
                                                   ) -> None:
    rrd = tmp_path / "session.rrd"
    res = subprocess.run(cli_command("view", str(puzzle_recording), "-o", str(rrd)),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    reader = verified_reader(rrd)
    [recording] = reader.recordings()
    assert recording.recording_id == "viewer1"
    assert recording.application_id == "jisa-puzzle"  # the layout's: one blueprint each
    [saved] = reader.blueprints()
    assert saved.application_id == "jisa-puzzle"
    store = reader.store(store=recording)
    paths = set(store.schema().entity_paths())
    for agent in ("puzzle1", "puzzle2"):
        assert {f"/puzzle/{agent}/assembly", f"/puzzle/{agent}/completion",
                f"/puzzle/{agent}/review", f"/puzzle/{agent}/solved"} <= paths
    assert "/puzzle/puzzle1/review/pieces" in paths and "/log" in paths
    summary = store.summary()
    assert "sim_time" in summary and "event" in summary
    assert "TextLog:text" in summary


def test_view_rejects_bad_arguments(tmp_path: Path) -> None:
    res = subprocess.run(cli_command("view", str(tmp_path / "nope.mcap"), "-o",
                                     str(tmp_path / "x.rrd")), capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and "no such file" in res.stderr


def test_live_projection_of_a_running_session(tmp_path: Path) -> None:
    """`jisa view --live` as a child of the session, writing the live stream to a file."""
    live = tmp_path / "live.rrd"
    sc = puzzle_scenario("jisa", SMALL, agent={"sc_policy": "entropy", "sc_threshold": 3.0})
    result = Launcher(sc, 1, tmp_path / "run", "live1", console=Console(quiet=True),
                      live_view=["-o", str(live)]).run()
    assert result.ok, result.reason
    reader = verified_reader(live)
    [recording] = reader.recordings()
    assert (recording.application_id, recording.recording_id) == ("jisa-puzzle", "live1")
    paths = set(reader.store(store=recording).schema().entity_paths())
    assert {"/puzzle/puzzle1/solved", "/puzzle/puzzle2/solved", "/log"} <= paths
    assert reader.blueprints()
