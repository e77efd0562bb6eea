"""The one fold of `slam.map_delta` (`bus_schema.slam.fold_map_delta`) on hand-made
deltas, the copying `apply_delta` built on it, and the publishing step the coordinator
and the headset share (`next_delta`): folding what it publishes gives the grid back."""

from __future__ import annotations

import numpy as np
import pytest

from agents.grid.deltas import apply_delta, next_delta
from agents.grid.geometry import GridGeometry
from bus_schema.slam import SlamMapDelta, fold_map_delta

U, F, X = -1, 0, 100
NO_INDEX = np.zeros(0, np.int64)


def _delta(keyframe: bool, index: list[int], values: list[int], rows: int = 2,
           cols: int = 3) -> SlamMapDelta:
    return SlamMapDelta("robot", 0, keyframe, 0.0, 0.0, 0.1, rows, cols,
                        np.array(index, np.int64), np.array(values, np.int8))


def test_keyframe_is_a_new_grid_and_a_delta_writes_in_place() -> None:
    key = _delta(True, [], [U, F, X, U, F, X])
    grid = key.fold(None)
    assert grid.tolist() == [[U, F, X], [U, F, X]] and grid.dtype == np.int8
    assert not np.shares_memory(grid, key.values)  # the event's array stays as it was
    same = _delta(False, [0, 5], [X, F]).fold(grid)
    assert same is grid and grid.tolist() == [[X, F, X], [U, F, F]]
    assert _delta(False, [], []).fold(grid) is grid  # an empty delta changes nothing
    again = _delta(True, [], [F] * 6).fold(grid)
    assert again is not grid and (again == F).all() and grid[0, 0] == X


def test_fold_writes_through_a_grid_that_is_not_contiguous() -> None:
    base = np.full((2, 6), U, np.int8)
    view = base[:, ::2]  # 2 x 3, strided
    out = fold_map_delta(view, False, 2, 3, np.array([1, 5]), np.array([X, F], np.int8))
    assert out is view and base.tolist() == [[U, U, X, U, U, U], [U, U, U, U, F, U]]


@pytest.mark.parametrize("grid, delta, why", [
    (None, _delta(False, [1], [X]), "keyframe of its grid first"),
    (np.full((3, 3), U, np.int8), _delta(False, [1], [X]), "keyframe of its grid first"),
    (np.full((2, 3), U, np.int8), _delta(False, [6], [X]), "out of the grid"),
    (np.full((2, 3), U, np.int8), _delta(False, [-1], [X]), "out of the grid"),
    (np.full((2, 3), U, np.int8), _delta(False, [1, 2], [X]), "not matching"),
    (None, _delta(True, [], [F] * 5), "carries 5 values"),
])
def test_a_delta_that_does_not_fit_raises_and_leaves_the_grid(
        grid: np.ndarray | None, delta: SlamMapDelta, why: str) -> None:
    before = None if grid is None else grid.copy()
    with pytest.raises(ValueError, match=why):
        delta.fold(grid)
    assert grid is None or np.array_equal(grid, before)


def test_apply_delta_folds_onto_a_copy() -> None:
    grid = _delta(True, [], [U] * 6).fold(None)
    out = apply_delta(grid, False, 2, 3, np.array([4]), np.array([X], np.int8))
    assert out is not grid and out[1, 1] == X and (grid == U).all()
    key = apply_delta(grid, True, 2, 3, NO_INDEX, np.full(6, F, np.int8))
    assert key is not grid and (key == F).all() and (grid == U).all()


def test_next_delta_keyframes_changed_cells_and_round_trip() -> None:
    g = GridGeometry(0.0, 0.0, 0.1, 4, 5)
    rng = np.random.default_rng(3)
    published: np.ndarray | None = None
    folded: np.ndarray | None = None
    seq = 0
    for step in range(12):
        grid = rng.choice(np.array([U, F, X], np.int8), size=(4, 5)) if step % 4 else \
            (published.copy() if published is not None else np.full((4, 5), U, np.int8))
        ev = next_delta("headset", seq, 3, g, published, grid)
        if ev is None:  # nothing changed and no keyframe due
            assert published is not None and np.array_equal(published, grid) and seq % 3
            continue
        assert ev.keyframe == (published is None or seq % 3 == 0) and ev.seq == seq
        if not ev.keyframe:
            assert ev.index.tolist() == np.flatnonzero(published != grid).tolist()
        folded = ev.fold(folded)
        assert np.array_equal(folded, grid)
        published, seq = grid.copy(), seq + 1
    assert seq > 4
