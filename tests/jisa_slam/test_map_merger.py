"""The paper's merge rules, one test each, on hand-made 1 x N grids, plus the helpers
the coordinator folds deltas and edits with."""

from __future__ import annotations

import numpy as np

from agents.grid.deltas import apply_delta, changed
from agents.grid.edits import edit_cells
from agents.grid.geometry import GridGeometry, paste
from bus_schema.interventions import DrawLine, FreeRegion, SetCells
from coordinator.map_merger import ar_merge, global_merge

U, F, X = -1, 0, 100


def g(*values: int) -> np.ndarray:
    return np.array([values], dtype=np.int8)


def test_human_edits_win_over_both_maps() -> None:
    robot = g(X, F, X, F, U)
    headset = g(X, F, F, X, U)
    edits = g(F, X, F, X, X)
    assert ar_merge(robot, headset, edits).tolist() == edits.tolist()
    # no edit: the maps decide
    assert ar_merge(robot, headset, g(U, U, U, U, U))[0, :2].tolist() == [X, F]


def test_occupied_wins_when_robot_and_headset_disagree() -> None:
    robot = g(X, F, F, X, U, F)
    headset = g(F, X, F, X, X, U)
    none = g(U, U, U, U, U, U)
    # disagreement -> occupied; agreement kept; one side unknown -> the other side
    assert ar_merge(robot, headset, none).tolist() == g(X, X, F, X, X, F).tolist()


def test_what_the_robot_learns_since_the_ar_merge_propagates() -> None:
    ar = g(F, X, F, U, F)
    robot_ref = g(F, X, U, U, F)
    robot_now = g(F, X, X, F, F)  # learned: cell 2 occupied, cell 3 free
    assert global_merge(ar, robot_ref, robot_now).tolist() == g(F, X, X, F, F).tolist()
    # what the robot did not change keeps the merged value (a human free edit stays)
    ar2 = g(F, F)
    assert global_merge(ar2, g(X, X), g(X, X)).tolist() == g(F, F).tolist()


def test_cell_set_occupied_by_ar_merger_and_seen_free_by_robot_stays_occupied() -> None:
    ar = g(X, X, F)
    robot_ref = g(F, U, X)
    robot_now = g(F, F, F)  # the LiDAR sees free space under a table top
    out = global_merge(ar, robot_ref, robot_now)
    assert out.tolist() == g(X, X, F).tolist()


def test_delta_fold_paste_and_changed() -> None:
    grid = apply_delta(None, True, 2, 3, np.zeros(0, np.int64), np.arange(6, dtype=np.int8))
    grid2 = apply_delta(grid, False, 2, 3, np.array([4]), np.array([X], np.int8))
    assert changed(grid, grid2).tolist() == [4]
    src = GridGeometry(1.0, 1.0, 0.5, 2, 2)
    dst = GridGeometry(0.0, 0.0, 0.5, 4, 4)
    out = paste(np.full((2, 2), X, np.int8), src, dst)
    assert out[2:4, 2:4].tolist() == [[X, X], [X, X]] and (out[:2] == U).all()


def test_edits_rasterise_and_outside_cells_are_refused() -> None:
    idx, v = edit_cells(DrawLine(0, 0, 0, 3), 4, 4)  # type: ignore[misc]
    assert v == X and sorted(idx.tolist()) == [0, 1, 2, 3]
    idx, v = edit_cells(FreeRegion(1, 1, 2, 2), 4, 4)  # type: ignore[misc]
    assert v == F and sorted(idx.tolist()) == [5, 6, 9, 10]
    why = edit_cells(SetCells(np.array([[0, 9]], np.int32), True), 4, 4)
    assert isinstance(why, str) and "outside" in why
