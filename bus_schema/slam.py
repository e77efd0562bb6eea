"""Event kinds of the collaborative SLAM application (paper: "JISA in Collaborative
SLAM").

Frames: every pose and every grid is in the robot's map frame (metres, radians); the
headset's frame is aligned with it (the paper's known transform). Grids share one
geometry `(x0, y0, delta, rows, cols)`: cell `(row, col)` covers
`[x0 + col*delta, x0 + (col+1)*delta) x [y0 + row*delta, ...)`. Occupancy values are
`-1` unknown, `0` free, `100` occupied.

Who publishes what: the world simulator (or the log world, from the `slam.log` chunks
the launcher reads out of a recorded log) `slam.scan` and `slam.truth`; the robot
`slam.pose`, `slam.map_delta` (layer `robot`), `slam.cmd`, `slam.trajectory` and
`slam.finished`; the
headset `slam.map_delta` (layer `headset`); the coordinator `slam.map_delta` (layer
`global`); the simulated supervisor `slam.walk` and `slam.finished`. Only the
simulated supervisor and the summary read `slam.truth`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .registry import Event, event_kind, upcaster
from .types import Array, ArraySpec

RANGES = ArraySpec(dtypes=("<f8",), ndim=(1,), max_elements=1 << 16)
COV = ArraySpec(dtypes=("<f8",), ndim=(2,), max_elements=9)
CELL_INDEX = ArraySpec(dtypes=("<i8",), ndim=(1,), max_elements=1 << 24)
CELL_VALUES = ArraySpec(dtypes=("|i1",), ndim=(1,), max_elements=1 << 24)
ROUTE = ArraySpec(dtypes=("<f8",), ndim=(2,), max_elements=1 << 14)
SCAN_IDS = ArraySpec(dtypes=("<i8",), ndim=(1,), max_elements=1 << 20)
PATH = ArraySpec(dtypes=("<f8",), ndim=(2,), max_elements=3 << 20)
PARTICLES = ArraySpec(dtypes=("<f8",), ndim=(2,), max_elements=3 << 14)
LOG_STAMPS = ArraySpec(dtypes=("<i8",), ndim=(1,), max_elements=1 << 12)
LOG_RANGES = ArraySpec(dtypes=("<f8",), ndim=(2,), max_elements=1 << 20)
LOG_POSES = ArraySpec(dtypes=("<f8",), ndim=(2,), max_elements=3 << 12)
Pose = tuple[float, float, float]


def pose_of(p: Any) -> Pose:
    """An (x, y, theta) sequence or array as the plain `Pose` of an event field."""
    return (float(p[0]), float(p[1]), float(p[2]))


@event_kind("slam.scan")
@dataclass(frozen=True)
class SlamScan(Event):
    """One 2D LiDAR scan with the odometry pose at that instant. Beam k points at
    `angle_min + k * angle_step` in the robot frame; a miss reads exactly `max_range`."""

    scan: int
    ranges: Array(RANGES)  # type: ignore[valid-type]
    angle_min: float
    angle_step: float
    max_range: float
    odom: Pose


@event_kind("slam.log")
@dataclass(frozen=True)
class SlamLog(Event):
    """A chunk of a recorded laser log, as the launcher read it, for the log world to
    play: scans `first` to `first + K - 1` of `total`. Scan k is due at session time
    `stamps_ns[k]` (log time since the first scan); `ranges` (K, beams), beam b at
    `angle_min + b * angle_step`, a reading of `max_range` or more is no return;
    `odom` (K, 3) the odometry pose at each scan (a corrected log's synthesised from
    its trajectory); `truth` (K, 3) the log's reference trajectory, or (0, 3) when it
    has none. `source` names the log."""

    source: str
    first: int
    total: int
    stamps_ns: Array(LOG_STAMPS)  # type: ignore[valid-type]
    ranges: Array(LOG_RANGES)  # type: ignore[valid-type]
    angle_min: float
    angle_step: float
    max_range: float
    odom: Array(LOG_POSES)  # type: ignore[valid-type]
    truth: Array(LOG_POSES)  # type: ignore[valid-type]


@event_kind("slam.truth")
@dataclass(frozen=True)
class SlamTruth(Event):
    """Ground truth at scan `scan`: the robot's true pose and the headset's (its
    tracking pose while it tracks; the supervisor carries it)."""

    scan: int
    robot: Pose
    headset: Pose


@event_kind("slam.cmd")
@dataclass(frozen=True)
class SlamCmd(Event):
    """The robot's velocity command, held until the next one (v m/s, w rad/s)."""

    v: float
    w: float
    reason: str = ""


def _no_particles() -> np.ndarray[Any, Any]:
    return np.zeros((0, 3), dtype=np.float64)


@event_kind("slam.pose", version=2)
@dataclass(frozen=True)
class SlamPose(Event):
    """The robot's estimate at scan `scan`: best particle pose, weighted mean and
    covariance of the particles, and `n_eff` of the last full update (the SC metric).
    `particles` (N, 3) holds the particles' poses (x, y, theta) at this scan (v2; a v1
    message decodes with none)."""

    scan: int
    pose: Pose
    mean: Pose
    covariance: Array(COV)  # type: ignore[valid-type]
    n_eff: float
    updated: bool
    corrected: bool = False
    particles: Array(PARTICLES) = field(  # type: ignore[valid-type]
        default_factory=_no_particles
    )


@upcaster("slam.pose", from_version=1)
def _pose_v1_v2(body: dict[str, Any]) -> dict[str, Any]:
    """v1 carried no particles: an empty (0, 3) array."""
    body["particles"] = {"dtype": "<f8", "shape": [0, 3], "data": b""}
    return body


@event_kind("slam.map_delta")
@dataclass(frozen=True)
class SlamMapDelta(Event):
    """Changed cells of a layer's occupancy grid since its previous delta. A keyframe
    has the whole grid row-major in `values` and an empty `index`; otherwise
    `values[k]` is the new value of flat cell `index[k] = row * cols + col`."""

    layer: Literal["robot", "headset", "global"]
    seq: int
    keyframe: bool
    x0: float
    y0: float
    delta: float
    rows: int
    cols: int
    index: Array(CELL_INDEX)  # type: ignore[valid-type]
    values: Array(CELL_VALUES)  # type: ignore[valid-type]

    @property
    def geometry(self) -> tuple[float, float, float, int, int]:
        """(x0, y0, delta, rows, cols) of the layer's grid."""
        return self.x0, self.y0, self.delta, self.rows, self.cols

    def fold(self, grid: OccupancyGrid | None) -> OccupancyGrid:
        """`fold_map_delta` of this delta: `grid` is changed in place unless this is a
        keyframe."""
        return fold_map_delta(grid, self.keyframe, self.rows, self.cols, self.index,
                              self.values)

    def fold_layer(self, previous: tuple[OccupancyGrid, tuple[float, float, float, int, int]]
                   | None) -> OccupancyGrid:
        """`fold` onto the layer's `previous` (grid, geometry); where there is none yet,
        or it has another geometry, onto a grid of unknown cells (-1) of this delta's: a
        recording may start after a keyframe, and a layer's grid may grow."""
        if previous is None or previous[1] != self.geometry:
            return self.fold(np.full((self.rows, self.cols), -1, np.int8))
        return self.fold(previous[0])


OccupancyGrid = NDArray[np.int8]


def fold_map_delta(grid: OccupancyGrid | None, keyframe: bool, rows: int, cols: int,
                   index: NDArray[np.int64], values: NDArray[np.int8]) -> OccupancyGrid:
    """Fold one `slam.map_delta` onto the previous grid of its layer and return the grid.

    A keyframe returns a new grid (its values). Otherwise the changed cells are written
    into `grid` itself, which is returned: the caller must own it (pass a copy to keep
    the old grid), which is what makes a session's fold linear in the cells changed
    rather than in deltas times grid size. A delta that does not fit (no keyframe yet,
    another shape, an index outside the grid) raises `ValueError` and leaves `grid`
    unchanged."""
    if keyframe:
        if values.size != rows * cols:
            raise ValueError(f"a keyframe of {rows}x{cols} cells carries {values.size} values")
        return values.reshape(rows, cols).astype(np.int8)
    if grid is None or grid.shape != (rows, cols):
        raise ValueError("a map delta needs the keyframe of its grid first")
    if index.size != values.size or (index.size and (index.min() < 0
                                                      or index.max() >= rows * cols)):
        raise ValueError("map delta index out of the grid or not matching its values")
    np.put(grid, index, values)  # in place, whatever the strides
    return grid


@event_kind("slam.walk")
@dataclass(frozen=True)
class SlamWalk(Event):
    """The supervisor's walk (it carries the headset): a route of (x, y) waypoints
    replacing the current one (empty: keep it), or a pause/resume."""

    route: Array(ROUTE)  # type: ignore[valid-type]
    paused: bool = False
    speed: float = 1.0


@event_kind("slam.finished")
@dataclass(frozen=True)
class SlamFinished(Event):
    """The robot has tried every navigation goal, or the supervisor has done its part."""

    reached: int = 0
    unreachable: int = 0
    detail: str = ""


@event_kind("slam.trajectory")
@dataclass(frozen=True)
class SlamTrajectory(Event):
    """The robot's SLAM result when it finishes: the best particle's own path through
    resampling (GMapping's trajectory tree), the poses its map was built from.
    `poses[k]` (x, y, theta) is its pose at scan `scans[k]`. Unlike the `slam.pose`
    stream, which follows whichever particle was best at each scan, this path is
    consistent with the final map."""

    scans: Array(SCAN_IDS)  # type: ignore[valid-type]
    poses: Array(PATH)  # type: ignore[valid-type]
