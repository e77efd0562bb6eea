"""One solved puzzle as a JSON-ready record (used by the CLI and the benchmark)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.compatibility import mgc_bytes
from agents.puzzle.errors import PuzzleInputError
from agents.puzzle.metrics import accuracy, appearance_direct, to_placement, upright_pieces
from agents.puzzle.pieces import Puzzle, grid_shape, make_puzzle
from agents.puzzle.solver import Solution, SolverOptions, solve

#: autonomous: the solver alone; sc: the puzzle agent asks the simulated supervisor on low
#: self-confidence; jisa: SC requests, SA deletions and trim-frame approval.
MODES: tuple[str, ...] = ("autonomous", "sc", "jisa")


def check_memory(n_pieces: int) -> None:
    """Refuse a puzzle whose MGC matrix (twice, with scratch) would not fit in free memory."""
    import psutil

    need = 2 * mgc_bytes(n_pieces)
    free = int(psutil.virtual_memory().available)
    if need > free:
        raise PuzzleInputError(
            f"{n_pieces} pieces need about {need / 2**30:.1f} GiB for the compatibility"
            f" matrix, {free / 2**30:.1f} GiB is free: use larger pieces"
        )


def run_puzzle(
    image: NDArray[np.generic],
    piece_size: int,
    seed: int,
    options: SolverOptions | None = None,
) -> tuple[dict[str, Any], Puzzle, Solution]:
    """Cut, shuffle (from ``seed``), solve and score; ``seconds`` times the solver only
    (compatibility, reconstruction, trimming, filling), not the cutting."""
    rows, cols = grid_shape(int(image.shape[0]), int(image.shape[1]), piece_size)
    check_memory(rows * cols)
    puzzle = make_puzzle(image, piece_size, seed)
    start = time.perf_counter()
    solution = solve(puzzle.pieces, puzzle.rows, puzzle.cols, options or SolverOptions())
    seconds = time.perf_counter() - start
    piece, turns = to_placement(solution.grid, solution.turns, puzzle.origin, puzzle.turns)
    acc = accuracy(piece, turns)
    record: dict[str, Any] = {
        "direct": acc.direct,
        "neighbor": acc.neighbor,
        "direct_appearance": appearance_direct(
            piece, turns, upright_pieces(puzzle.pieces, puzzle.origin, puzzle.turns)),
        "perfect": acc.perfect,
        "pieces": puzzle.n_pieces,
        "rows": puzzle.rows,
        "cols": puzzle.cols,
        "piece_size": piece_size,
        "seconds": seconds,
        "clusters_after_tbr": solution.clusters_left,
        "placement": [
            [[int(p), int(q)] for p, q in zip(prow, qrow, strict=True)]
            for prow, qrow in zip(piece.tolist(), turns.tolist(), strict=True)
        ],
    }
    return record, puzzle, solution
