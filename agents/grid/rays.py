"""The cells a beam traverses (compiled in ``ray_kernel``).

An integer DDA: cell ``t`` of a ray of ``n = max(|dx|, |dy|)`` steps is
``start + floor(t * d / n + 1/2)``, the same cells a Bresenham traversal visits; the ray's
own end cell is not one of its traversed cells.
"""

from __future__ import annotations

import numpy as np

from agents.grid.geometry import Index, IntArray
from agents.grid.ray_kernel import trace


def trace_rays(start: IntArray, end: IntArray, labels: Index | None = None,
               dtype: type[np.signedinteger] = np.int64) -> tuple[Index, Index, Index]:
    """Cells traversed by rays ``start[k] -> end[k]`` ((K, 2) (col, row) each).

    Returns ``(cols, rows, ray)`` of every traversed cell *excluding* each ray's end
    cell, in ray order; ``ray`` says which ray a cell belongs to (``labels[ray]`` when
    ``labels`` is given). ``cols`` and ``rows`` have type ``dtype``.
    """
    start = np.ascontiguousarray(start, dtype=np.int64).reshape(-1, 2)
    end = np.ascontiguousarray(end, dtype=np.int64).reshape(-1, 2)
    lab = np.arange(len(start), dtype=np.int64) if labels is None else np.ascontiguousarray(
        labels, dtype=np.int64)
    cols, rows, ray = trace(start, end, lab)
    out_ray: Index = ray if labels is None else ray.astype(np.asarray(labels).dtype, copy=False)
    return cols.astype(dtype, copy=False), rows.astype(dtype, copy=False), out_ray
