from __future__ import annotations

import numpy as np
import pytest

from agents.puzzle.metrics import accuracy, direct_comparison, neighbor_comparison, to_placement

ROWS, COLS = 3, 4
N_PAIRS = ROWS * (COLS - 1) + (ROWS - 1) * COLS  # 17
TRUTH = np.arange(ROWS * COLS, dtype=np.int64).reshape(ROWS, COLS)
ZERO = np.zeros((ROWS, COLS), dtype=np.int64)


def test_the_true_solution_is_perfect() -> None:
    acc = accuracy(TRUTH, ZERO)
    assert (acc.direct, acc.neighbor, acc.perfect) == (1.0, 1.0, True)


def test_shifted_solution_has_low_direct_and_high_neighbour() -> None:
    shifted = np.roll(TRUTH, 1, axis=1)  # every piece one cell to the right, last column wraps
    assert direct_comparison(shifted, ZERO) == 0.0
    # Lost: the 3 horizontal pairs between original columns 2 and 3.
    assert neighbor_comparison(shifted, ZERO) == pytest.approx(14 / N_PAIRS)


def test_a_solution_turned_half_way_counts_as_right() -> None:
    turned = np.rot90(TRUTH, 2)
    acc = accuracy(turned, ZERO + 2)
    assert (acc.direct, acc.neighbor, acc.perfect) == (1.0, 1.0, True)
    # The same cells without turning the pieces is all wrong.
    assert accuracy(turned, ZERO).direct == 0.0
    assert accuracy(turned, ZERO).neighbor == 0.0


def test_a_quarter_turn_counts_only_on_a_square_grid() -> None:
    square = np.arange(9, dtype=np.int64).reshape(3, 3)
    assert direct_comparison(np.rot90(square, 1), np.ones((3, 3), dtype=np.int64)) == 1.0


def test_one_turned_piece_and_one_empty_cell() -> None:
    turns = ZERO.copy()
    turns[1, 1] = 1
    assert direct_comparison(TRUTH, turns) == pytest.approx(11 / 12)
    assert neighbor_comparison(TRUTH, turns) == pytest.approx(13 / N_PAIRS)  # its 4 pairs lost
    holed = TRUTH.copy()
    holed[0, 0] = -1
    assert direct_comparison(holed, ZERO) == pytest.approx(11 / 12)
    assert neighbor_comparison(holed, ZERO) == pytest.approx(15 / N_PAIRS)


def test_to_placement_composes_the_shuffle_turns() -> None:
    origin = np.array([2, 0, 1, 3], dtype=np.int64)
    piece_turns = np.array([1, 0, 3, 2], dtype=np.int64)
    grid = np.array([[1, 2], [0, -1]], dtype=np.int64)
    turns = np.array([[0, 1], [3, 0]], dtype=np.int64)
    piece, q = to_placement(grid, turns, origin, piece_turns)
    np.testing.assert_array_equal(piece, [[0, 1], [2, -1]])
    np.testing.assert_array_equal(q, [[0, 0], [0, 0]])
