from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from agents.puzzle.compatibility import Compatibility
from agents.puzzle.pieces import cut
from agents.puzzle.trimming import (
    _turn_layout,
    apply_frame,
    fill,
    fill_clusters,
    neighbour_counts,
    piece_confidence,
    solution_cost,
    trim_frame,
    trim_frames,
)


def test_the_frame_holding_most_pieces_wins_in_portrait_too() -> None:
    # Target is 2 rows x 3 cols; the assembly is a 3x2 portrait block plus a stray piece.
    layout = np.array(
        [[0, 0, 0, 0], [1, 0, 1, 0], [2, 1, 0, 0], [3, 1, 1, 0], [4, 2, 0, 0], [5, 2, 1, 0],
         [6, 5, 4, 2]], dtype=np.int64,
    )  # fmt: skip
    frame = trim_frame(layout, 2, 3)
    assert (frame.y, frame.x, frame.height, frame.width) == (0, 0, 3, 2)
    assert frame.turns == 1 and frame.pieces_inside == 6 and frame.score == 6.0
    grid, turns, trimmed = apply_frame(layout, frame, 2, 3)
    assert trimmed == [6]
    # A counter-clockwise quarter turn of the portrait block.
    np.testing.assert_array_equal(grid, [[1, 3, 5], [0, 2, 4]])
    np.testing.assert_array_equal(turns, np.ones((2, 3)))


def test_neighbour_counts() -> None:
    grid = np.array([[0, -1, 1], [-1, -1, 2]], dtype=np.int64)
    np.testing.assert_array_equal(neighbour_counts(grid), [[0, 2, 1], [1, 1, 1]])


def test_filling_puts_removed_pieces_back(photo: NDArray[np.uint8]) -> None:
    pieces, rows, cols = cut(photo, 28)
    compat = Compatibility.from_pieces(pieces)
    grid = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    turns = np.zeros_like(grid)
    holes = [(0, 0), (2, 3), (2, 4), (5, 7)]
    pool = []
    for y, x in holes:
        pool.append(int(grid[y, x]))
        grid[y, x] = -1
    filled, filled_turns = fill(compat, grid, turns, pool)
    np.testing.assert_array_equal(filled, np.arange(rows * cols).reshape(rows, cols))
    assert not filled_turns.any()


def test_trim_frames_are_ranked_by_pieces_inside() -> None:
    layout = np.array([[k, k // 4, k % 4, 0] for k in range(10)], dtype=np.int64)  # 3 rows, ragged
    frames = trim_frames(layout, 2, 4, k=5)
    counts = [f.pieces_inside for f in frames]
    assert counts == sorted(counts, reverse=True)
    assert frames[0] == trim_frame(layout, 2, 4)
    assert (frames[0].y, frames[0].x, frames[0].pieces_inside) == (0, 0, 8)


def test_solution_cost_prefers_the_true_solution(photo: NDArray[np.uint8]) -> None:
    pieces, rows, cols = cut(photo, 28)
    compat = Compatibility.from_pieces(pieces)
    grid = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    turns = np.zeros_like(grid)
    true_cost = solution_cost(compat, grid, turns)
    assert true_cost < solution_cost(compat, np.roll(grid, 1, axis=1), turns)
    assert true_cost == pytest.approx(solution_cost(compat, np.rot90(grid, 2), turns + 2))


def test_flat_pieces_carry_no_confidence_and_do_not_pull_the_frame() -> None:
    rng = np.random.default_rng(2)
    image = rng.integers(0, 256, size=(56, 112, 3)).astype(np.uint8)
    image[:, 56:] = 0  # the right half is four identical black pieces
    pieces, _, _ = cut(image, 28)
    compat = Compatibility.from_pieces(pieces)
    conf = piece_confidence(compat)
    assert np.all(conf[[2, 3, 6, 7]] == 0.0)
    # A 1x2 frame over a row of two textured pieces and a black one sticking out on the left.
    layout = np.array([[2, 0, 0, 0], [0, 0, 1, 0], [1, 0, 2, 0]], dtype=np.int64)
    assert trim_frame(layout, 1, 2).x == 0  # by count, the first of two equal placements
    assert trim_frame(layout, 1, 2, conf).x == 1  # by confidence, the textured pair


def test_a_leftover_cluster_goes_back_whole_and_turned(photo: NDArray[np.uint8]) -> None:
    pieces, rows, cols = cut(photo, 28)
    compat = Compatibility.from_pieces(pieces)
    truth = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    grid, turns = truth.copy(), np.zeros_like(truth)
    grid[2:4, 3:6] = -1  # a 2x3 block of pieces is missing
    block = [[int(truth[y, x]), y - 2, x - 3, 0] for y in range(2, 4) for x in range(3, 6)]
    # Hand it over turned a quarter turn, as another cluster of the TBR could be.
    layout = _turn_layout(np.array(block, dtype=np.int64), 1)
    single = np.array([[int(truth[0, 0]), 0, 0, 0]], dtype=np.int64)
    grid[0, 0] = -1
    filled, filled_turns, loose = fill_clusters(compat, grid, turns, [single, layout])
    assert loose == [int(truth[0, 0])]
    np.testing.assert_array_equal(filled[2:4, 3:6], truth[2:4, 3:6])
    assert not filled_turns[2:4, 3:6].any()
