"""Accuracy of a solution (paper, "Implementation and Experiments").

A *placement* is a ``rows x cols`` pair of arrays: ``piece[y, x]`` the row-major
index of the original piece shown in cell ``(y, x)`` (-1 = empty cell) and
``turns[y, x]`` the quarter turns (as ``numpy.rot90``) the original shows there.
The true solution is ``piece[y, x] = y * cols + x`` with all turns 0.

* direct: fraction of cells holding the right piece with the right rotation;
  the solver only knows the image size, not its orientation, so the best of the
  global rotations that keep the grid shape (2, or 4 for a square grid) counts.
* neighbor: fraction of the truly adjacent pairs that are adjacent in the
  solution with the same relative placement and rotation (rotation invariant).
* perfect: every cell right (direct == 1).

A secondary figure, never a replacement for ``direct``: *appearance-equivalent* direct
accuracy (:func:`appearance_direct`), where a cell also counts as right when the piece
it holds, with its rotation, is pixel-identical to the true piece of that cell (flat sky,
black background: pieces no one can tell apart). ``direct`` stays the primary metric.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.pieces import piece_looks
from agents.puzzle.tbr import STEP

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class Accuracy:
    direct: float
    neighbor: float
    perfect: bool


def to_placement(
    grid: IntArray, turns: IntArray, origin: IntArray, piece_turns: IntArray
) -> tuple[IntArray, IntArray]:
    """Solver grid (shuffled piece ids and their turns) -> placement in original terms.

    Shuffled piece ``k`` is original ``origin[k]`` already turned ``piece_turns[k]`` times.
    """
    filled = grid >= 0
    safe = np.where(filled, grid, 0)
    piece = np.where(filled, origin[safe], -1)
    q = np.where(filled, (piece_turns[safe] + turns) % 4, 0)
    return piece.astype(np.int64), q.astype(np.int64)


def _global_rotations(piece: IntArray, turns: IntArray
                      ) -> Iterator[tuple[IntArray, IntArray, IntArray]]:
    """(pieces, their turns, true piece of each cell) for each global rotation of the
    solution that fits the true grid: a solution is judged up to a rotation of the
    whole picture."""
    rows, cols = piece.shape
    truth = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    for g in (0, 1, 2, 3):
        p = np.rot90(piece, g)
        if p.shape == truth.shape:
            yield p, (np.rot90(turns, g) + g) % 4, truth


def best_rotation(piece: IntArray, turns: IntArray) -> int:
    """The quarter turns (counter-clockwise, as `np.rot90`) that bring a solution into
    the photograph's own orientation: the global rotation under which the most pieces
    sit where they belong (the solver itself knows the picture only up to a turn)."""
    best, score = 0, -1.0
    rows, cols = piece.shape
    truth = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    for g in (0, 1, 2, 3):
        p = np.rot90(piece, g)
        if p.shape != truth.shape:
            continue
        t = (np.rot90(turns, g) + g) % 4
        s = float(np.mean((p == truth) & (t == 0)))
        if s > score:
            best, score = g, s
    return best


def direct_comparison(piece: IntArray, turns: IntArray) -> float:
    return max((float(np.mean((p == truth) & (t == 0)))
                for p, t, truth in _global_rotations(piece, turns)), default=0.0)


def upright_pieces(pieces: NDArray[np.generic], origin: IntArray, piece_turns: IntArray
                   ) -> NDArray[np.generic]:
    """The original pieces upright, in original order, from the shuffled ones."""
    out = np.empty_like(pieces)
    for k in range(len(pieces)):
        out[int(origin[k])] = np.rot90(pieces[k], -int(piece_turns[k]))
    return out


def appearance_direct(piece: IntArray, turns: IntArray,
                      originals: NDArray[np.generic]) -> float:
    """Direct accuracy where a cell is right when its piece, turned as it shows, has
    exactly the pixels of the true piece of that cell (``originals[k]``: original piece
    ``k`` upright). Best of the same global rotations as :func:`direct_comparison`;
    never below it."""
    looks = piece_looks(np.asarray(originals))
    best = 0.0
    for p, t, truth in _global_rotations(piece, turns):
        placed = p >= 0
        shown = looks[np.where(placed, p, 0), t]
        best = max(best, float(np.mean(placed & (shown == looks[truth, 0]))))
    return best


def neighbor_comparison(piece: IntArray, turns: IntArray) -> float:
    rows, cols = piece.shape
    n_pairs = rows * (cols - 1) + (rows - 1) * cols
    ys, xs = np.nonzero(piece >= 0)
    p, q = piece[ys, xs], turns[ys, xs]
    pr, pc = np.divmod(p, cols)
    correct = 0
    # (original side, neighbour offset in the original, piece has such a neighbour)
    for side, offset, has in ((3, 1, pc < cols - 1), (2, cols, pr < rows - 1)):
        step = np.array(STEP, dtype=np.int64)[(side + q) % 4]
        ny, nx = ys + step[:, 0], xs + step[:, 1]
        inside = has & (ny >= 0) & (ny < rows) & (nx >= 0) & (nx < cols)
        nyc, nxc = np.clip(ny, 0, rows - 1), np.clip(nx, 0, cols - 1)
        ok = inside & (piece[nyc, nxc] == p + offset) & (turns[nyc, nxc] == q)
        correct += int(ok.sum())
    return float(correct) / float(n_pairs)


def accuracy(piece: IntArray, turns: IntArray) -> Accuracy:
    d = direct_comparison(piece, turns)
    return Accuracy(d, neighbor_comparison(piece, turns), d == 1.0)
