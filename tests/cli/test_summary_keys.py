from __future__ import annotations

from pathlib import Path

from recorder.puzzle_summary import COUNT_KEYS, puzzle_summary
from recorder.reader import read_envelopes

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "puzzle-session.mcap"


def test_every_puzzle_row_has_its_counts_even_when_they_are_zero() -> None:
    """summary.json: a script reading row["deleted_pieces"] must not get a KeyError for
    a puzzle nobody intervened on."""
    summary = puzzle_summary(read_envelopes(GOLDEN))
    assert summary["puzzles"]
    for row in summary["puzzles"].values():
        for key in COUNT_KEYS:
            assert isinstance(row[key], int) and row[key] >= 0
        # every request the agent made was closed exactly once
        assert row["requests"] == row["merge_requests"] + row["trim_requests"] == \
            row["approved"] + row["declined"] + row["placed"] + row["timed_out"] + \
            row["trim_edits"] + row["open"]
        assert row["supervisor_busy_s"] > 0
    assert sum(row["deleted_pieces"] for row in summary["puzzles"].values()) == 0
    # one supervisor: its busy time is at most the session's, and at least each puzzle's
    busy = [row["supervisor_busy_s"] for row in summary["puzzles"].values()]
    end = max(e.stamp_ns for e in read_envelopes(GOLDEN)) / 1e9
    assert max(busy) <= summary["supervisor_busy_s"] <= min(sum(busy), end)
