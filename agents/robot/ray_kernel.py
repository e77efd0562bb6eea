"""Compiled ray casting into the tiled particle maps (numba).

The map update walks every cell of every beam of every particle (about half a
million cells a scan at 30 particles and 180 beams); as numpy passes that was a
dozen arrays of that length per scan. Here the rays are walked twice, once to mark
the tiles to make private (``touch_tiles``) and, after copy on write, once to list
the cells with their pool index (``traced_cells``), with the same integer DDA and
the same index arithmetic as ``grid`` describes, so the cells, and the maps, are
exactly those of the array formulation. ``trace`` lists a ray's cells alone (the
simulator's and the map merger's ray casting).

Cell ``t`` of a ray of ``n = max(|dx|, |dy|)`` steps from ``start`` is
``floor(start + 1/2 + t * d / n)`` per axis; the ray's own end cell is not one of
its traversed cells.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

IntArray = NDArray[np.int64]


@njit(cache=True, nogil=True)
def _steps(start: IntArray, end: IntArray, i: int) -> tuple[int, float, float, float, float]:
    """Ray ``i``: its number of cells and the DDA's origin and increments."""
    dc, dr = end[i, 0] - start[i, 0], end[i, 1] - start[i, 1]
    n = max(abs(dc), abs(dr))
    safe = float(max(n, 1))
    # floor(start + 1/2 + t*d/n): rounds halves up like the integer DDA would.
    return n, start[i, 0] + 0.5, start[i, 1] + 0.5, dc / safe, dr / safe


@njit(cache=True, nogil=True)
def _total(start: IntArray, end: IntArray) -> int:
    """How many cells the rays traverse in all."""
    total = 0
    for i in range(start.shape[0]):
        total += _steps(start, end, i)[0]
    return total


@njit(cache=True, nogil=True)
def trace(start: IntArray, end: IntArray, labels: IntArray) -> tuple[IntArray, IntArray,
                                                                     IntArray]:
    """(cols, rows, label) of every traversed cell of rays ``start[k] -> end[k]``."""
    total = _total(start, end)
    cols = np.empty(total, dtype=np.int64)
    rows = np.empty(total, dtype=np.int64)
    ray = np.empty(total, dtype=np.int64)
    j = 0
    for i in range(start.shape[0]):
        n, sc, sr, qc, qr = _steps(start, end, i)
        for t in range(n):
            cols[j] = math.floor(sc + t * qc)
            rows[j] = math.floor(sr + t * qr)
            ray[j] = labels[i]
            j += 1
    return cols, rows, ray


@njit(cache=True, nogil=True)
def touch_tiles(start: IntArray, end: IntArray, labels: IntArray, geo: IntArray,
                touched: NDArray[np.bool_]) -> None:
    """Mark the tile-table positions of every cell the rays traverse or end in.

    ``geo`` = (row_off, col_off, tile shift, tile rows, tile cols); ``start``/``end``
    are geometry (col, row) cells, ``labels`` the particle of each ray.
    """
    row_off, col_off, sh, tile_rows, tile_cols = geo[0], geo[1], geo[2], geo[3], geo[4]
    for i in range(start.shape[0]):
        n, sc, sr, qc, qr = _steps(start, end, i)
        base = labels[i] * tile_rows
        for t in range(n + 1):
            if t < n:
                col = math.floor(sc + t * qc) + col_off
                row = math.floor(sr + t * qr) + row_off
            else:
                col, row = end[i, 0] + col_off, end[i, 1] + row_off
            touched[(base + (row >> sh)) * tile_cols + (col >> sh)] = True


@njit(cache=True, nogil=True)
def traced_cells(start: IntArray, end: IntArray, labels: IntArray, geo: IntArray,
                 table: NDArray[np.int32]) -> tuple[NDArray[np.int32], NDArray[np.int32],
                                                    NDArray[np.int32], IntArray]:
    """Every traversed cell: (particle, tile-grid row, tile-grid col, pool index)."""
    row_off, col_off, sh, tile_rows, tile_cols = geo[0], geo[1], geo[2], geo[3], geo[4]
    mask = (1 << sh) - 1
    total = _total(start, end)
    part = np.empty(total, dtype=np.int32)
    rows = np.empty(total, dtype=np.int32)
    cols = np.empty(total, dtype=np.int32)
    index = np.empty(total, dtype=np.int64)
    j = 0
    for i in range(start.shape[0]):
        n, sc, sr, qc, qr = _steps(start, end, i)
        p = labels[i]
        base = p * tile_rows
        for t in range(n):
            col = math.floor(sc + t * qc) + col_off
            row = math.floor(sr + t * qr) + row_off
            tile = int(table[(base + (row >> sh)) * tile_cols + (col >> sh)])
            part[j], rows[j], cols[j] = p, row, col
            index[j] = (tile << (2 * sh)) | ((row & mask) << sh) | (col & mask)
            j += 1
    return part, rows, cols, index


@njit(cache=True, nogil=True)
def update_cells(flat: NDArray[np.int16], free_index: IntArray, hit_index: IntArray,
                 l_free: int, l_occ: int, lo: int, hi: int, threshold: int,
                 ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """One scan's log-odds update: every cell changes at most once.

    All old values are read before any is written, so a cell traversed by several
    beams takes ``l_free`` once, and a hit cell (written last) takes ``l_occ`` on its
    old value whether or not a beam also traversed it. Returns (hit cells that became
    occupied, free cells that stopped being occupied).
    """
    before_free = np.empty(len(free_index), dtype=np.int32)
    before_hit = np.empty(len(hit_index), dtype=np.int32)
    for k in range(len(free_index)):
        before_free[k] = flat[free_index[k]]
    for k in range(len(hit_index)):
        before_hit[k] = flat[hit_index[k]]
    lost = np.empty(len(free_index), dtype=np.bool_)
    for k in range(len(free_index)):
        v = min(max(before_free[k] + l_free, lo), hi)
        flat[free_index[k]] = v
        lost[k] = before_free[k] > threshold and not v > threshold
    gained = np.empty(len(hit_index), dtype=np.bool_)
    for k in range(len(hit_index)):
        v = min(max(before_hit[k] + l_occ, lo), hi)
        flat[hit_index[k]] = v
        gained[k] = v > threshold and not before_hit[k] > threshold
    return gained, lost
