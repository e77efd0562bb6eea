"""The one occupancy-to-grey conversion the viewer, `jisa inspect` and the SLAM CLI share."""

from __future__ import annotations

import numpy as np

from agents.grid.render import occupancy_image


def test_unknown_grey_free_white_occupied_black_row_for_row() -> None:
    grid = np.array([[-1, 0, 100], [49, 50, 0]], np.int8)
    img = occupancy_image(grid)
    assert img.dtype == np.uint8 and img.tolist() == [[128, 255, 0], [128, 0, 255]]
