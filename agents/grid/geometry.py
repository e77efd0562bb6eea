"""Where an occupancy grid sits in the world, and the values of its cells.

Row index = y, column index = x; cell ``(row, col)`` covers
``[x0 + col*delta, x0 + (col+1)*delta) x [y0 + row*delta, ...)``. A grid's cells are
``UNKNOWN`` (-1), ``FREE`` (0) or ``OCCUPIED`` (100), as in a ROS occupancy grid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]
#: Cell and tile indices: int64, or int32 where the arithmetic is known to fit.
Index = NDArray[np.int64] | NDArray[np.int32]
FloatArray = NDArray[np.float64]
#: An occupancy grid: one int8 per cell, rows x cols.
Grid = NDArray[np.int8]

UNKNOWN = np.int8(-1)
FREE = np.int8(0)
OCCUPIED = np.int8(100)


@dataclass(frozen=True)
class GridGeometry:
    """Where a grid sits in the world: lower-left corner, cell size, rows x cols."""

    x0: float
    y0: float
    delta: float
    rows: int
    cols: int

    @staticmethod
    def covering(xmin: float, ymin: float, xmax: float, ymax: float, delta: float) -> GridGeometry:
        x0 = math.floor(xmin / delta) * delta
        y0 = math.floor(ymin / delta) * delta
        cols = math.floor((xmax - x0) / delta) + 1
        rows = math.floor((ymax - y0) / delta) + 1
        return GridGeometry(x0, y0, delta, max(rows, 1), max(cols, 1))

    @property
    def xmax(self) -> float:
        return self.x0 + self.cols * self.delta

    @property
    def ymax(self) -> float:
        return self.y0 + self.rows * self.delta

    def to_cells(self, xy: FloatArray) -> IntArray:
        """(..., 2) world points -> (..., 2) integer (col, row); may lie outside."""
        c = np.floor((xy[..., 0] - self.x0) / self.delta)
        r = np.floor((xy[..., 1] - self.y0) / self.delta)
        return np.stack([c, r], axis=-1).astype(np.int64)

    def cell_centers(self) -> tuple[FloatArray, FloatArray]:
        xs = self.x0 + (np.arange(self.cols) + 0.5) * self.delta
        ys = self.y0 + (np.arange(self.rows) + 0.5) * self.delta
        return xs.astype(np.float64), ys.astype(np.float64)

    def contains(self, xmin: float, ymin: float, xmax: float, ymax: float) -> bool:
        return xmin >= self.x0 and ymin >= self.y0 and xmax < self.xmax and ymax < self.ymax

    def offset_of(self, other: GridGeometry) -> tuple[int, int]:
        """(col, row) of ``other``'s cell (0, 0) inside this grid (same delta)."""
        return (round((other.x0 - self.x0) / self.delta), round((other.y0 - self.y0) / self.delta))


def geometry_of(config: Mapping[str, Any]) -> GridGeometry:
    """The shared geometry an agent's config names under ``geometry``."""
    g = config["geometry"]
    return GridGeometry(float(g["x0"]), float(g["y0"]), float(g["delta"]), int(g["rows"]),
                        int(g["cols"]))


def unknown_grid(geometry: GridGeometry) -> Grid:
    return np.full((geometry.rows, geometry.cols), UNKNOWN, dtype=np.int8)


def paste(grid: Grid, src: GridGeometry, dst: GridGeometry) -> Grid:
    """`grid` (of geometry `src`) resampled into `dst` (same resolution): cells outside
    `src` are unknown, cells of `src` outside `dst` are dropped."""
    if src == dst:
        return grid
    if abs(src.delta - dst.delta) > 1e-9:
        raise ValueError(f"grid resolution {src.delta} differs from the shared {dst.delta}")
    out = unknown_grid(dst)
    dc, dr = dst.offset_of(src)
    r0, c0 = max(dr, 0), max(dc, 0)
    r1, c1 = min(dr + src.rows, dst.rows), min(dc + src.cols, dst.cols)
    if r1 > r0 and c1 > c0:
        out[r0:r1, c0:c1] = grid[r0 - dr:r1 - dr, c0 - dc:c1 - dc]
    return out
