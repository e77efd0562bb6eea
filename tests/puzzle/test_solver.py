from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from agents.puzzle.metrics import accuracy, to_placement
from agents.puzzle.pieces import make_puzzle
from agents.puzzle.solver import solve


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_small_textured_photograph_solves_perfectly(photo: NDArray[np.uint8], seed: int) -> None:
    puzzle = make_puzzle(photo, 28, seed)
    solution = solve(puzzle.pieces, puzzle.rows, puzzle.cols)
    piece, turns = to_placement(solution.grid, solution.turns, puzzle.origin, puzzle.turns)
    acc = accuracy(piece, turns)
    assert acc.perfect, (acc.direct, acc.neighbor)


def test_same_seed_same_solution(photo: NDArray[np.uint8]) -> None:
    # A low-texture crop (sky-free but smooth) so that the result is not trivially perfect.
    smooth = np.ascontiguousarray(photo[:, :, :].astype(np.float32) // 32 * 32)
    a = make_puzzle(smooth, 14, 4)
    s1 = solve(a.pieces, a.rows, a.cols)
    s2 = solve(a.pieces.copy(), a.rows, a.cols)
    np.testing.assert_array_equal(s1.grid, s2.grid)
    np.testing.assert_array_equal(s1.turns, s2.turns)
    assert sorted(s1.grid.ravel().tolist()) == list(range(a.n_pieces))
