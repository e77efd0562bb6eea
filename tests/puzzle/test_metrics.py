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


def _originals() -> np.ndarray:
    rng = np.random.default_rng(0)
    pieces = rng.integers(0, 255, size=(ROWS * COLS, 3, 3, 3)).astype(np.uint8)
    pieces[[1, 6]] = 0  # two flat black pieces: identical in every rotation
    pieces[7] = np.rot90(pieces[2], 1)  # piece 7 looks like piece 2 turned once
    return pieces


def test_appearance_counts_look_alikes_as_right_and_nothing_else() -> None:
    from agents.puzzle.metrics import appearance_direct, upright_pieces

    originals = _originals()
    assert appearance_direct(TRUTH, ZERO, originals) == 1.0
    swapped = TRUTH.copy()
    swapped.flat[[1, 6]] = [6, 1]  # the two black pieces swapped
    turns = ZERO.copy()
    turns.flat[1] = 3  # and one of them turned: still the same pixels
    assert direct_comparison(swapped, turns) == pytest.approx(10 / 12)
    assert appearance_direct(swapped, turns, originals) == 1.0
    # Piece 2 where 7 belongs, turned once: it shows exactly 7's pixels; 7 in 2's place
    # turned three times shows 2's.
    alike = TRUTH.copy()
    alike.flat[[2, 7]] = [7, 2]
    t = ZERO.copy()
    t.flat[7], t.flat[2] = 1, 3
    assert appearance_direct(alike, t, originals) == 1.0
    t.flat[7] = 0  # unturned it does not look the same: wrong in both metrics
    assert appearance_direct(alike, t, originals) == pytest.approx(11 / 12)
    distinct = TRUTH.copy()
    distinct.flat[[0, 3]] = [3, 0]
    assert appearance_direct(distinct, ZERO, originals) == pytest.approx(10 / 12)
    assert appearance_direct(np.full_like(TRUTH, -1), ZERO, originals) == 0.0
    # upright_pieces undoes the shuffle's turns.
    origin = np.array([5, 0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 11])
    shuffled_turns = np.arange(12) % 4
    shuffled = np.stack([np.rot90(originals[o], k)
                         for o, k in zip(origin, shuffled_turns, strict=True)])
    assert np.array_equal(upright_pieces(shuffled, origin, shuffled_turns), originals)
