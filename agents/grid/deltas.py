"""Map deltas (`bus_schema.slam.SlamMapDelta`): folding one into a grid, and the delta
that brings a subscriber from the grid it holds to a new one (the publishing step the
robot, the headset and the coordinator share). A keyframe carries every cell; a delta
between keyframes the changed cells only."""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from agents.grid.geometry import Grid, GridGeometry
from bus_schema.slam import SlamMapDelta, fold_map_delta


def apply_delta(grid: Grid | None, keyframe: bool, rows: int, cols: int,
                index: NDArray[np.int64], values: NDArray[np.int8]) -> Grid:
    """Fold one map delta onto a copy of the previous grid of its layer (`grid` is left
    as it was). A caller that owns its grid folds in place with
    `bus_schema.slam.fold_map_delta` instead: this copy costs the whole grid per delta."""
    base = grid.copy() if grid is not None and not keyframe else grid
    return fold_map_delta(base, keyframe, rows, cols, index, values)


def changed(old: Grid | None, new: Grid) -> NDArray[np.int64]:
    """Flat indices of the cells that differ (every cell when there is no old grid)."""
    if old is None or old.shape != new.shape:
        return np.arange(new.size, dtype=np.int64)
    return np.flatnonzero(old.reshape(-1) != new.reshape(-1)).astype(np.int64)


def delta_event(layer: Literal["robot", "headset", "global"], seq: int, keyframe: bool,
                g: GridGeometry, index: NDArray[np.int64], values: NDArray[np.int8]
                ) -> SlamMapDelta:
    return SlamMapDelta(layer, seq, keyframe, float(g.x0), float(g.y0), float(g.delta),
                        int(g.rows), int(g.cols), index.astype(np.int64),
                        values.astype(np.int8))


def next_delta(layer: Literal["robot", "headset", "global"], seq: int, keyframe_every: int,
               g: GridGeometry, published: Grid | None, grid: Grid) -> SlamMapDelta | None:
    """The `seq`-th delta of a layer that brings its subscribers from `published` (what
    they hold, None before the first delta) to `grid`: a keyframe every
    `keyframe_every` deltas and first, otherwise the changed cells; None when nothing
    changed and no keyframe is due."""
    keyframe = published is None or seq % keyframe_every == 0
    index = changed(published, grid)
    if not keyframe and index.size == 0:
        return None
    flat = grid.reshape(-1)
    if keyframe:
        return delta_event(layer, seq, True, g, np.zeros(0, np.int64), flat.copy())
    return delta_event(layer, seq, False, g, index, flat[index].copy())
