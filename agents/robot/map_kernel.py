"""Compiled ray casting into the tiled particle maps (numba).

The map update walks every cell of every beam of every particle (about half a
million cells a scan at 30 particles and 180 beams); as numpy passes that was a
dozen arrays of that length per scan. Here the rays are walked twice, once to mark
the tiles to make private (``touch_tiles``) and, after copy on write, once to list
the cells with their pool index (``trace_into``, ``traced_cells``), then the scan's
log-odds update is applied (``update_into``), with the same integer DDA as
``agents.grid.ray_kernel`` and the same index arithmetic as ``particle_maps``
describes, so the cells, and the maps, are exactly those of the array formulation.
``ParticleMaps.integrate`` runs each kernel on runs of whole particles at once.

numba's on-disk cache is keyed on this file: after a change to
``agents/grid/ray_kernel.py`` alone, clear ``__pycache__`` here too.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from agents.grid.ray_kernel import ray_cell_count, ray_steps

IntArray = NDArray[np.int64]


@njit(cache=True, nogil=True)
def touch_tiles(start: IntArray, end: IntArray, labels: IntArray, geo: IntArray,
                touched: NDArray[np.bool_]) -> None:
    """Mark the tile-table positions of every cell the rays traverse or end in.

    ``geo`` = (row_off, col_off, tile shift, tile rows, tile cols); ``start``/``end``
    are geometry (col, row) cells, ``labels`` the particle of each ray.
    """
    row_off, col_off, sh, tile_rows, tile_cols = geo[0], geo[1], geo[2], geo[3], geo[4]
    for i in range(start.shape[0]):
        n, sc, sr, qc, qr = ray_steps(start, end, i)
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
    total = ray_cell_count(start, end)
    part = np.empty(total, dtype=np.int32)
    rows = np.empty(total, dtype=np.int32)
    cols = np.empty(total, dtype=np.int32)
    index = np.empty(total, dtype=np.int64)
    trace_into(start, end, labels, geo, table, part, rows, cols, index)
    return part, rows, cols, index


@njit(cache=True, nogil=True)
def trace_into(start: IntArray, end: IntArray, labels: IntArray, geo: IntArray,
               table: NDArray[np.int32], part: NDArray[np.int32], rows: NDArray[np.int32],
               cols: NDArray[np.int32], index: IntArray) -> None:
    """``traced_cells`` into given arrays of ``ray_cell_count`` cells (views of a
    larger output: rays of other particles fill the rest at the same time)."""
    row_off, col_off, sh, tile_rows, tile_cols = geo[0], geo[1], geo[2], geo[3], geo[4]
    mask = (1 << sh) - 1
    j = 0
    for i in range(start.shape[0]):
        n, sc, sr, qc, qr = ray_steps(start, end, i)
        p = labels[i]
        base = p * tile_rows
        for t in range(n):
            col = math.floor(sc + t * qc) + col_off
            row = math.floor(sr + t * qr) + row_off
            tile = int(table[(base + (row >> sh)) * tile_cols + (col >> sh)])
            part[j], rows[j], cols[j] = p, row, col
            index[j] = (tile << (2 * sh)) | ((row & mask) << sh) | (col & mask)
            j += 1


@njit(cache=True, nogil=True)
def update_into(flat: NDArray[np.int16], free_a: IntArray, free_b: IntArray,
                hit_index: IntArray, l_free: int, l_occ: int, lo: int, hi: int,
                threshold: int, lost_a: NDArray[np.bool_], lost_b: NDArray[np.bool_],
                gained: NDArray[np.bool_]) -> None:
    """One scan's log-odds update: every cell changes at most once.

    All old values are read before any is written, so a cell traversed by several
    beams takes ``l_free`` once, and a hit cell (written last) takes ``l_occ`` on its
    old value whether or not a beam also traversed it. The free cells come as two lists
    (``free_a`` the traversed cells, ``free_b`` the ends of max-range beams); the
    outputs, into given arrays: per free cell, whether it stopped being occupied
    (``lost_a``, ``lost_b``), per hit cell whether it became occupied (``gained``).
    Calls on disjoint sets of cells (other particles' private tiles) may run at once.
    """
    na, nb, nh = len(free_a), len(free_b), len(hit_index)
    before = np.empty(na + nb, dtype=np.int32)
    before_hit = np.empty(nh, dtype=np.int32)
    for k in range(na):
        before[k] = flat[free_a[k]]
    for k in range(nb):
        before[na + k] = flat[free_b[k]]
    for k in range(nh):
        before_hit[k] = flat[hit_index[k]]
    for k in range(na + nb):
        v = min(max(before[k] + l_free, lo), hi)
        lost_k = before[k] > threshold and not v > threshold
        if k < na:
            flat[free_a[k]] = v
            lost_a[k] = lost_k
        else:
            flat[free_b[k - na]] = v
            lost_b[k - na] = lost_k
    for k in range(nh):
        v = min(max(before_hit[k] + l_occ, lo), hi)
        flat[hit_index[k]] = v
        gained[k] = v > threshold and not before_hit[k] > threshold
