"""Trimming and filling (paper, "Trimming and Filling").

Trimming: a frame of the true size, in landscape and in portrait, is moved over
the assembled cluster; the placement holding the most pieces wins (ties: the
first in (orientation, row, column) order). The frame content is turned so the
result has the true ``rows x cols`` shape; pieces outside the frame are trimmed.

Filling: holes are filled one at a time, always a hole with the most placed
neighbours first; it gets the trimmed piece and rotation whose sides fit the
neighbours best (lowest mean MGC).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.compatibility import Compatibility
from agents.puzzle.tbr import STEP

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class TrimFrame:
    """A frame over a cluster layout: top-left ``(y, x)`` in layout coordinates,
    ``height x width`` cells, and the quarter turns that bring it to ``rows x cols``.
    The JISA layer may move it (any ``y``, ``x``, and ``turns`` 0 or 1 for a
    non-square grid) before :func:`apply_frame`."""

    y: int
    x: int
    height: int
    width: int
    turns: int
    pieces_inside: int
    #: What the frame maximises: pieces inside, or their summed weight.
    score: float


def _occupancy(layout: IntArray, values: NDArray[np.float64]) -> NDArray[np.float64]:
    h = int(layout[:, 1].max()) + 1
    w = int(layout[:, 2].max()) + 1
    occ = np.zeros((h, w), dtype=np.float64)
    occ[layout[:, 1], layout[:, 2]] = values
    return occ


def _window_sums(occ: NDArray[np.float64], fh: int, fw: int) -> NDArray[np.float64]:
    """Sum of ``occ`` under every placement of an ``fh x fw`` window, overhang allowed."""
    h, w = occ.shape
    pad = np.zeros((h + 2 * fh, w + 2 * fw), dtype=np.float64)
    pad[fh : fh + h, fw : fw + w] = occ
    s = np.zeros((pad.shape[0] + 1, pad.shape[1] + 1), dtype=np.float64)
    s[1:, 1:] = pad.cumsum(0).cumsum(1)
    return np.asarray(s[fh:, fw:] - s[:-fh, fw:] - s[fh:, :-fw] + s[:-fh, :-fw])


def trim_frames(
    layout: IntArray,
    rows: int,
    cols: int,
    k: int = 1,
    weights: NDArray[np.float64] | None = None,
) -> list[TrimFrame]:
    """The ``k`` best frame placements (landscape and portrait) over ``layout``.

    Without ``weights`` the best frame holds the most pieces (the paper). With
    per-piece ``weights`` it holds the most weight (see :func:`piece_confidence`).
    Ranked by that, then orientation (landscape first), row, column.
    """
    ones = np.ones(len(layout), dtype=np.float64)
    values = ones if weights is None else np.asarray(weights, dtype=np.float64)[layout[:, 0]]
    occ = _occupancy(layout, values)
    count = _occupancy(layout, ones)
    found: list[TrimFrame] = []
    shapes = [(rows, cols, 0)] if rows == cols else [(rows, cols, 0), (cols, rows, 1)]
    for fh, fw, turns in shapes:
        scores = _window_sums(occ, fh, fw).ravel()
        counts = _window_sums(count, fh, fw)
        width = counts.shape[1]
        for idx in np.argsort(-scores, kind="stable")[:k].tolist():
            cy, cx = divmod(idx, width)
            score = round(float(scores[idx]), 9)
            found.append(TrimFrame(cy - fh, cx - fw, fh, fw, turns, round(counts[cy, cx]), score))
    found.sort(key=lambda f: (-f.score, f.turns, f.y, f.x))
    return found[:k]


def trim_frame(
    layout: IntArray, rows: int, cols: int, weights: NDArray[np.float64] | None = None
) -> TrimFrame:
    """The frame placement holding the most pieces (or weight) of ``layout``: the trim frame."""
    return trim_frames(layout, rows, cols, 1, weights)[0]


def piece_confidence(compat: Compatibility) -> NDArray[np.float64]:
    """Per piece, how distinctive its best-fitting side is: ``max_side (1 - best / second)``.

    0 for a piece whose every side fits several partners equally well (flat, saturated
    or repeated content), near 1 for a piece with one unmistakable neighbour.
    """
    e = np.arange(compat.mgc.shape[0], dtype=np.int64)
    d = np.float64(compat.delta)
    best = compat.mgc[e, compat.best].astype(np.float64)
    ratio = (best + d) / (compat.second.astype(np.float64) + d)
    side = np.clip(1.0 - ratio, 0.0, 1.0)
    return np.asarray(side.reshape(-1, 4).max(axis=1))


def solution_cost(compat: Compatibility, grid: IntArray, turns: IntArray) -> float:
    """Sum of ``log(1 + normalised MGC)`` over all adjacent pairs of a grid (lower is better).

    The logarithm keeps a few very bad pairs (normalised scores reach 1e3 where the
    second-best score of an edge is tiny) from outweighing everything else.
    """
    left = 4 * grid[:, :-1] + (3 - turns[:, :-1]) % 4
    right = 4 * grid[:, 1:] + (1 - turns[:, 1:]) % 4
    top = 4 * grid[:-1] + (2 - turns[:-1]) % 4
    bottom = 4 * grid[1:] + (0 - turns[1:]) % 4
    e = np.concatenate([left.ravel(), top.ravel()])
    f = np.concatenate([right.ravel(), bottom.ravel()])
    return float(np.sum(np.log1p(compat.normalised(e, f).astype(np.float64))))


def apply_frame(
    layout: IntArray, frame: TrimFrame, rows: int, cols: int
) -> tuple[IntArray, IntArray, list[int]]:
    """Cut ``layout`` to ``frame``: returns ``(grid, turns, trimmed)``.

    ``grid`` is ``rows x cols`` piece ids (-1 = hole), ``turns`` their quarter turns,
    ``trimmed`` the pieces left outside, in ascending order.
    """
    grid = -np.ones((frame.height, frame.width), dtype=np.int64)
    turns = np.zeros((frame.height, frame.width), dtype=np.int64)
    trimmed: list[int] = []
    for piece, y, x, t in layout.tolist():
        fy, fx = y - frame.y, x - frame.x
        if 0 <= fy < frame.height and 0 <= fx < frame.width:
            grid[fy, fx] = piece
            turns[fy, fx] = t
        else:
            trimmed.append(piece)
    if frame.turns:
        # Turning the whole frame a quarter turn counter-clockwise turns every piece too.
        grid = np.rot90(grid, frame.turns)
        turns = np.where(grid >= 0, (np.rot90(turns, frame.turns) + frame.turns) % 4, 0)
    assert grid.shape == (rows, cols)
    return np.ascontiguousarray(grid), np.ascontiguousarray(turns), sorted(trimmed)


def _hole_scores(
    compat: Compatibility, grid: IntArray, turns: IntArray, y: int, x: int, pool: IntArray
) -> tuple[NDArray[np.float64], int]:
    """Mean MGC of every (pool piece, rotation) in hole (y, x); ``(len(pool), 4)``."""
    rows, cols = grid.shape
    total = np.zeros((len(pool), 4), dtype=np.float64)
    neighbours = 0
    rot = np.arange(4)
    for d, (dy, dx) in enumerate(STEP):
        ny, nx = y + dy, x + dx
        if not (0 <= ny < rows and 0 <= nx < cols) or grid[ny, nx] < 0:
            continue
        q, tq = int(grid[ny, nx]), int(turns[ny, nx])
        f = 4 * q + ((d + 2) - tq) % 4  # neighbour's side facing the hole
        e = 4 * pool[:, None] + (d - rot[None, :]) % 4  # candidate's side facing the neighbour
        total += compat.mgc[e, f]
        neighbours += 1
    return total / max(neighbours, 1), neighbours


def neighbour_counts(grid: IntArray) -> NDArray[np.int64]:
    """Number of placed 4-neighbours of every cell."""
    occ = np.pad((grid >= 0).astype(np.int64), 1)
    return occ[:-2, 1:-1] + occ[2:, 1:-1] + occ[1:-1, :-2] + occ[1:-1, 2:]


def fill(
    compat: Compatibility, grid: IntArray, turns: IntArray, pool: list[int]
) -> tuple[IntArray, IntArray]:
    """Fill every hole of ``grid`` with pieces of ``pool`` (most-neighbours-first)."""
    grid, turns = grid.copy(), turns.copy()
    remaining = np.array(sorted(pool), dtype=np.int64)
    holes = int((grid < 0).sum())
    if len(remaining) < holes:
        raise ValueError(f"{holes} holes but only {len(remaining)} pieces to fill them")
    while (grid < 0).any():
        counts = np.where(grid < 0, neighbour_counts(grid), -1)
        y, x = divmod(int(np.argmax(counts)), grid.shape[1])
        scores, _ = _hole_scores(compat, grid, turns, y, x, remaining)
        k, r = divmod(int(np.argmin(scores)), 4)
        grid[y, x] = remaining[k]
        turns[y, x] = r
        remaining = np.delete(remaining, k)
    return grid, turns


def _turn_layout(layout: IntArray, turns: int) -> IntArray:
    """A cluster layout turned ``turns`` quarter turns counter-clockwise, shifted to 0."""
    out = layout.copy()
    for _ in range(turns % 4):
        y, x = out[:, 1].copy(), out[:, 2].copy()
        out[:, 1], out[:, 2] = -x, y
        out[:, 3] = (out[:, 3] + 1) % 4
    out[:, 1] -= out[:, 1].min()
    out[:, 2] -= out[:, 2].min()
    return out


def _placement_cost(
    compat: Compatibility, grid: IntArray, turns: IntArray, block: IntArray, oy: int, ox: int
) -> float:
    """Mean ``log(1 + normalised MGC)`` of the pairs a block placed at (oy, ox) makes with
    the grid; ``inf`` if it touches nothing."""
    rows, cols = grid.shape
    es: list[int] = []
    fs: list[int] = []
    inside = {(int(y) + oy, int(x) + ox) for y, x in block[:, 1:3].tolist()}
    for q, y, x, t in block.tolist():
        gy, gx = y + oy, x + ox
        for d, (dy, dx) in enumerate(STEP):
            ny, nx = gy + dy, gx + dx
            if not (0 <= ny < rows and 0 <= nx < cols) or (ny, nx) in inside:
                continue
            g = int(grid[ny, nx])
            if g < 0:
                continue
            es.append(4 * q + (d - t) % 4)
            fs.append(4 * g + (d + 2 - int(turns[ny, nx])) % 4)
    if not es:
        return float("inf")
    ratio = compat.normalised(np.array(es, dtype=np.int64), np.array(fs, dtype=np.int64))
    return float(np.mean(np.log1p(ratio.astype(np.float64))))


def fill_clusters(
    compat: Compatibility, grid: IntArray, turns: IntArray, layouts: list[IntArray]
) -> tuple[IntArray, IntArray, list[int]]:
    """Place whole clusters (2 pieces or more, largest first) into the holes of ``grid``.

    Each goes, in whichever of its 4 rotations and positions fits entirely in holes, where
    its pieces fit their new neighbours best; clusters that fit nowhere are returned as
    loose pieces for :func:`fill`, together with all singletons.
    """
    from scipy.signal import correlate2d

    grid, turns = grid.copy(), turns.copy()
    loose: list[int] = []
    for layout in sorted(layouts, key=lambda lay: (-len(lay), int(lay[:, 0].min()))):
        if len(layout) < 2:
            loose.extend(int(p) for p in layout[:, 0])
            continue
        best: tuple[float, int, int, int] | None = None
        holes = (grid < 0).astype(np.int64)
        for r in range(4):
            block = _turn_layout(layout, r)
            mask = np.zeros((int(block[:, 1].max()) + 1, int(block[:, 2].max()) + 1), np.int64)
            mask[block[:, 1], block[:, 2]] = 1
            if mask.shape[0] > grid.shape[0] or mask.shape[1] > grid.shape[1]:
                continue
            fits = correlate2d(holes, mask, mode="valid") == len(block)
            for oy, ox in zip(*np.nonzero(fits), strict=True):
                cost = _placement_cost(compat, grid, turns, block, int(oy), int(ox))
                if best is None or cost < best[0]:
                    best = (cost, r, int(oy), int(ox))
        if best is None or not np.isfinite(best[0]):
            loose.extend(int(p) for p in layout[:, 0])
            continue
        _, r, oy, ox = best
        block = _turn_layout(layout, r)
        grid[block[:, 1] + oy, block[:, 2] + ox] = block[:, 0]
        turns[block[:, 1] + oy, block[:, 2] + ox] = block[:, 3]
    return grid, turns, sorted(loose)
