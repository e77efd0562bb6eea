"""Images of occupancy grids, for the viewer, `jisa inspect` and the SLAM CLI (numpy
only, no I/O)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

#: grey levels: unknown mid grey, free white, occupied black
UNKNOWN_GREY, FREE_GREY, OCCUPIED_GREY = 128, 255, 0


def occupancy_image(grid: NDArray[Any]) -> NDArray[np.uint8]:
    """Grey image of an occupancy grid (`-1` unknown, `0` free, `>= 50` occupied), row
    for row: row 0 is the grid's first row (y0), so flip it (`[::-1]`) for north up."""
    img = np.full(grid.shape, UNKNOWN_GREY, np.uint8)
    img[grid == 0] = FREE_GREY
    img[grid >= 50] = OCCUPIED_GREY
    return img
