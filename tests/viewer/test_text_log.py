"""The Rerun log's text lines are the shared text log's (`viewer.log_lines`), the
Foxglove export's `/log` and the ROS 2 export's `/rosout`: projected from the golden
puzzle recording and a short SLAM session, line for line and level for level."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import rerun as rr

from bus_schema import Envelope
from bus_schema.slam import SlamFinished
from recorder.reader import read_recording
from tests.viewer.recordings import slam_recording
from viewer.log_lines import log_line
from viewer.projection import project

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "puzzle-session.mcap"
#: Rerun's name of the shared log's level.
RERUN_LEVEL = {"DEBUG": "DEBUG", "INFO": "INFO", "WARNING": "WARN", "ERROR": "ERROR"}


class Capture:
    """A recording stream that keeps what is logged to `log` and ignores the rest."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def log(self, path: str, entity: Any, *args: Any, **kwargs: Any) -> None:
        if path == "log" and isinstance(entity, rr.TextLog):
            batch = entity.text.as_arrow_array()  # type: ignore[union-attr]
            level = entity.level.as_arrow_array()  # type: ignore[union-attr]
            self.lines.append((str(level[0]), str(batch[0])))

    def __getattr__(self, name: str) -> Any:
        return lambda *args, **kwargs: None


def _compare(events: list[Envelope]) -> int:
    rec = Capture()
    project(events, rec)  # type: ignore[arg-type]
    # Rerun's SLAM view shows a run's end in its own panels, not in the text log.
    want = [(RERUN_LEVEL[level], text) for e in events
            if not isinstance(e.body, SlamFinished) and (line := log_line(e)) is not None
            for level, text in [line]]
    assert rec.lines == want
    return len(want)


def test_the_puzzle_session_logs_the_shared_lines() -> None:
    assert _compare(list(read_recording(GOLDEN).envelopes)) > 50


def test_a_slam_session_logs_the_shared_lines(tmp_path: Path) -> None:
    assert _compare(slam_recording(tmp_path / "slam.mcap", session="slamlog")) > 3
