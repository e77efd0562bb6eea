from __future__ import annotations

from pathlib import Path

from coordinator.puzzle_session import puzzle_summary
from recorder.reader import read_envelopes

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "puzzle-session.mcap"


def test_every_puzzle_row_has_its_counts_even_when_they_are_zero() -> None:
    """summary.json: a script reading row["interventions"] must not get a KeyError for
    a puzzle nobody intervened on."""
    summary = puzzle_summary(read_envelopes(GOLDEN))
    assert summary["puzzles"]
    for row in summary["puzzles"].values():
        for key in ("approve", "decline", "timeouts", "interventions"):
            assert isinstance(row[key], int) and row[key] >= 0
    assert sum(row["interventions"] for row in summary["puzzles"].values()) == 0
