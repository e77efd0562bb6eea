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

The grid operations both rules stand on (folding and publishing map deltas, pasting,
rasterising edits) are in `agents.grid`. Everything is vectorised numpy; nothing loops
over cells.
"""

from __future__ import annotations

import numpy as np

from agents.grid.geometry import FREE, OCCUPIED, UNKNOWN, Grid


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
