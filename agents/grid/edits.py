"""A supervisor's map edit (`bus_schema.interventions`: SetCells, DrawLine, FreeRegion)
as the flat cells it sets and the value they get: what the coordinator applies, the
console previews and the viewer draws."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.grid.geometry import FREE, OCCUPIED
from agents.grid.rays import trace_rays

#: The longest line a `DrawLine` may rasterise: longer than any map, so outside it.
MAX_LINE_CELLS = 1 << 20


def edit_cells(body: Any, rows: int, cols: int) -> tuple[NDArray[np.int64], int] | str:
    """Rasterise a map edit (SetCells, DrawLine, FreeRegion) into flat cell indices and
    the value they get, or a reason why the edit is rejected (outside the map)."""
    from bus_schema.interventions import DrawLine, FreeRegion, SetCells

    if isinstance(body, SetCells):
        cells = np.asarray(body.cells, dtype=np.int64).reshape(-1, 2)
        rr, cc = cells[:, 0], cells[:, 1]
        value = int(OCCUPIED if body.occupied else FREE)
    elif isinstance(body, DrawLine):
        if max(abs(body.r1 - body.r0), abs(body.c1 - body.c0)) > MAX_LINE_CELLS or \
                max(abs(body.r0), abs(body.c0), abs(body.r1), abs(body.c1)) >= 1 << 62:
            return (f"a line of {max(abs(body.r1 - body.r0), abs(body.c1 - body.c0))} cells "
                    f"to (row {body.r1}, col {body.c1}) is outside the {rows}x{cols} map")
        start = np.array([[body.c0, body.r0]], dtype=np.int64)
        end = np.array([[body.c1, body.r1]], dtype=np.int64)
        cols_, rows_, _ = trace_rays(start, end)
        cc = np.concatenate([cols_, end[:, 0]])
        rr = np.concatenate([rows_, end[:, 1]])
        value = int(OCCUPIED)
    elif isinstance(body, FreeRegion):
        if body.r0 > body.r1 or body.c0 > body.c1:
            return f"empty region rows {body.r0}..{body.r1}, cols {body.c0}..{body.c1}"
        # The first cell outside in raster order, found before any cell is made (a
        # region of 2^40 x 2^40 cells would not fit in memory).
        corner = (body.r0, body.c0) if not (0 <= body.r0 < rows and 0 <= body.c0 < cols) \
            else (body.r0, cols) if body.c1 >= cols else (rows, body.c0) if body.r1 >= rows \
            else None
        if corner is not None:
            return (f"cell (row {corner[0]}, col {corner[1]}) is outside the {rows}x{cols} "
                    "map")
        rr0, cc0 = np.mgrid[body.r0:body.r1 + 1, body.c0:body.c1 + 1]
        rr, cc = rr0.reshape(-1), cc0.reshape(-1)
        value = int(FREE)
    else:
        return f"{type(body).__name__} is not a map edit"
    outside = (rr < 0) | (rr >= rows) | (cc < 0) | (cc >= cols)
    if outside.any():
        k = int(np.argmax(outside))
        return (f"cell (row {int(rr[k])}, col {int(cc[k])}) is outside the {rows}x{cols} "
                "map")
    if rr.size == 0:
        return "the edit names no cell"
    return (rr * cols + cc).astype(np.int64), value
