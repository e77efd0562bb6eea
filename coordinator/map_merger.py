"""The SA-interaction handler's map mergers (paper: "SA-Interaction handler"), as pure
functions on occupancy grids of one geometry (`-1` unknown, `0` free, `100` occupied).

- **AR map merger** (`ar_merge`): the map the supervisor sees. Human edits win over
  both maps; where the robot and the headset both know a cell and disagree, occupied
  wins over free; where only one of them knows it, that one's value is taken.
- **Global map merger** (`global_merge`): the map every agent uses. It fuses the AR
  merge with the newest robot map: a cell the robot has changed since the robot map
  the AR merge was made from takes the robot's new value (what the robot has since
  learned propagates), except that a cell the AR merger set occupied and the robot
  now sees free stays occupied (an obstacle outside the LiDAR's plane must not be
  erased by the LiDAR, or the robot would run into it).

Also here: folding a map delta into a copy of a grid, pasting a grid of another extent into
the shared geometry, rasterising edits, and computing the delta between two grids (the
publishing step the coordinator and the headset share).
Everything is vectorised numpy; nothing loops over cells.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from agents.robot.grid import GridGeometry, trace_rays
from bus_schema.slam import SlamMapDelta, fold_map_delta

Grid = NDArray[np.int8]
UNKNOWN, FREE, OCCUPIED = -1, 0, 100


def unknown_grid(geometry: GridGeometry) -> Grid:
    return np.full((geometry.rows, geometry.cols), UNKNOWN, dtype=np.int8)


def ar_merge(robot: Grid, headset: Grid, edits: Grid) -> Grid:
    """The AR map merger: edits (not `-1`) over everything; robot vs headset:
    occupied over free; an unknown cell takes the other map's value."""
    merged = np.where(robot == UNKNOWN, headset, robot).astype(np.int8)
    disagree = (robot != UNKNOWN) & (headset != UNKNOWN) & (robot != headset)
    merged[disagree] = OCCUPIED
    return np.where(edits != UNKNOWN, edits, merged).astype(np.int8)


def global_merge(ar: Grid, robot_ref: Grid, robot_now: Grid) -> Grid:
    """The global map merger. `robot_ref` is the robot map the AR merge `ar` was made
    from, `robot_now` the newest robot map."""
    learned = (robot_now != UNKNOWN) & (robot_now != robot_ref)
    out = np.where(learned, robot_now, ar).astype(np.int8)
    out[(ar == OCCUPIED) & (robot_now == FREE)] = OCCUPIED
    return out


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


def edit_cells(body: Any, rows: int, cols: int) -> tuple[NDArray[np.int64], int] | str:
    """Rasterise a map edit (SetCells, DrawLine, FreeRegion) into flat cell indices and
    the value they get, or a reason why the edit is rejected (outside the map)."""
    from bus_schema.interventions import DrawLine, FreeRegion, SetCells

    if isinstance(body, SetCells):
        cells = np.asarray(body.cells, dtype=np.int64).reshape(-1, 2)
        rr, cc = cells[:, 0], cells[:, 1]
        value = OCCUPIED if body.occupied else FREE
    elif isinstance(body, DrawLine):
        start = np.array([[body.c0, body.r0]], dtype=np.int64)
        end = np.array([[body.c1, body.r1]], dtype=np.int64)
        cols_, rows_, _ = trace_rays(start, end)
        cc = np.concatenate([cols_, end[:, 0]])
        rr = np.concatenate([rows_, end[:, 1]])
        value = OCCUPIED
    elif isinstance(body, FreeRegion):
        if body.r0 > body.r1 or body.c0 > body.c1:
            return f"empty region rows {body.r0}..{body.r1}, cols {body.c0}..{body.c1}"
        rr0, cc0 = np.mgrid[body.r0:body.r1 + 1, body.c0:body.c1 + 1]
        rr, cc = rr0.reshape(-1), cc0.reshape(-1)
        value = FREE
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
