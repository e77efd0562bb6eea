"""The events the SLAM filter consumes and produces (plain frozen dataclasses).

The bus schema converts these to and from the wire; nothing here knows the bus.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.grid.geometry import GridGeometry

FloatArray = NDArray[np.float64]


def as_pose(value: object, name: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers (x, y, theta), got {value!r}")
    return arr


@dataclass(frozen=True)
class LaserScan:
    stamp_ns: int
    ranges: FloatArray  # (B,) metres
    angles: FloatArray  # (B,) radians, in the robot frame
    odom: FloatArray  # (3,) odometry pose of the robot at this scan
    #: JISA pose SC: when this scan's full update leaves ``N_eff / N`` below it, the
    #: filter holds the update (no resampling, the scan not yet in any map) until a
    #: ``PoseApproval`` or a ``PoseCorrection`` resolves it; 0: never hold.
    ask_below: float = 0.0

    def __post_init__(self) -> None:
        r = np.asarray(self.ranges, dtype=np.float64)
        a = np.asarray(self.angles, dtype=np.float64)
        if r.ndim != 1 or r.shape != a.shape or len(r) == 0:
            raise ValueError("ranges and angles must be 1-D arrays of the same non-zero length")
        object.__setattr__(self, "ranges", r)
        object.__setattr__(self, "angles", a)
        object.__setattr__(self, "odom", as_pose(self.odom, "odom"))


@dataclass(frozen=True)
class Odometry:
    stamp_ns: int
    pose: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "pose", as_pose(self.pose, "pose"))


@dataclass(frozen=True)
class PoseCorrection:
    """A supervisor's pose: mean ``mu`` (x, y, theta) and 3x3 covariance ``sigma``."""

    stamp_ns: int
    mu: FloatArray
    sigma: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "mu", as_pose(self.mu, "mu"))
        s = np.asarray(self.sigma, dtype=np.float64)
        if s.shape != (3, 3) or not np.all(np.isfinite(s)) or not np.allclose(s, s.T):
            raise ValueError("sigma must be a finite symmetric 3x3 matrix")
        if np.linalg.eigvalsh(s).min() < 0:
            raise ValueError("sigma must be positive semi-definite")
        object.__setattr__(self, "sigma", s)


@dataclass(frozen=True)
class PoseApproval:
    """The supervisor kept the estimate: a held full update goes on as it stood
    (resampling, then the scan into the maps)."""

    stamp_ns: int


@dataclass(frozen=True)
class PoseEstimate:
    stamp_ns: int
    pose: FloatArray  # best particle (highest accumulated likelihood)
    mean: FloatArray  # weighted mean of the particles (circular mean for theta)
    covariance: FloatArray  # 3x3 weighted covariance of the particles
    n_eff: float
    updated: bool  # this scan went through the full update
    resampled: bool
    corrected: bool = False  # produced by a PoseCorrection
    held: bool = False  # the full update is held for the supervisor (``ask_below``)


@dataclass(frozen=True)
class MapDelta:
    """Best particle's occupancy (-1 unknown, 0 free, 100 occupied), row-major.

    Keyframe: ``values`` is the whole grid (``index`` is empty). Otherwise
    ``values[k]`` is the new value of flat cell ``index[k]`` (row * cols + col).
    """

    stamp_ns: int
    seq: int
    keyframe: bool
    geometry: GridGeometry
    index: NDArray[np.int64]
    values: NDArray[np.int8]

    def apply(self, grid: NDArray[np.int8] | None) -> NDArray[np.int8]:
        """Fold this delta onto a previous grid (None before the first keyframe)."""
        g = self.geometry
        if self.keyframe:
            return self.values.reshape(g.rows, g.cols).copy()
        if grid is None or grid.shape != (g.rows, g.cols):
            raise ValueError("a map delta needs the grid of the previous keyframe")
        out = grid.copy()
        out.reshape(-1)[self.index] = self.values
        return out


Output = PoseEstimate | MapDelta
