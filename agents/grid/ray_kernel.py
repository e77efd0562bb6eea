"""Compiled ray casting (numba): the cells of every beam, listed.

``trace`` lists the cells of many rays at once (the simulator's LiDAR, the headset, the
line edits, the robot's free space); ``ray_steps`` and ``ray_cell_count`` are the DDA
that the robot's particle-map kernels (``agents.robot.map_kernel``) walk the same way.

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
def ray_steps(start: IntArray, end: IntArray, i: int) -> tuple[int, float, float, float, float]:
    """Ray ``i``: its number of cells and the DDA's origin and increments."""
    dc, dr = end[i, 0] - start[i, 0], end[i, 1] - start[i, 1]
    n = max(abs(dc), abs(dr))
    safe = float(max(n, 1))
    # floor(start + 1/2 + t*d/n): rounds halves up like the integer DDA would.
    return n, start[i, 0] + 0.5, start[i, 1] + 0.5, dc / safe, dr / safe


@njit(cache=True, nogil=True)
def ray_cell_count(start: IntArray, end: IntArray) -> int:
    """How many cells the rays traverse in all."""
    total = 0
    for i in range(start.shape[0]):
        total += ray_steps(start, end, i)[0]
    return total


@njit(cache=True, nogil=True)
def trace(start: IntArray, end: IntArray, labels: IntArray) -> tuple[IntArray, IntArray,
                                                                     IntArray]:
    """(cols, rows, label) of every traversed cell of rays ``start[k] -> end[k]``."""
    total = ray_cell_count(start, end)
    cols = np.empty(total, dtype=np.int64)
    rows = np.empty(total, dtype=np.int64)
    ray = np.empty(total, dtype=np.int64)
    j = 0
    for i in range(start.shape[0]):
        n, sc, sr, qc, qr = ray_steps(start, end, i)
        for t in range(n):
            cols[j] = math.floor(sc + t * qc)
            rows[j] = math.floor(sr + t * qr)
            ray[j] = labels[i]
            j += 1
    return cols, rows, ray
