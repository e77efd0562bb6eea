"""Typed bodies of SA-based interventions, one dataclass per intervention type.

The `intervention` event carries one of these as a tagged union (`type` on the wire).
Map cells are addressed as (row, col) of the shared occupancy grid; poses are in the
robot's map frame (metres, radians).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .types import Array, ArraySpec

CELLS = ArraySpec(dtypes=("<i4",), ndim=(2,), max_elements=1 << 24)


@dataclass(frozen=True)
class DeletePieces:
    """Puzzle: the supervisor judges these pieces of a cluster misplaced."""

    TYPE: ClassVar[str] = "puzzle.delete_pieces"
    cluster: int
    pieces: tuple[int, ...]


@dataclass(frozen=True)
class SetCells:
    """SLAM: set single cells occupied or free. `cells` is a (K, 2) array of (row, col)."""

    TYPE: ClassVar[str] = "map.set_cells"
    cells: Array(CELLS)  # type: ignore[valid-type]
    occupied: bool


@dataclass(frozen=True)
class DrawLine:
    """SLAM: a line of occupied cells from (r0, c0) to (r1, c1)."""

    TYPE: ClassVar[str] = "map.draw_line"
    r0: int
    c0: int
    r1: int
    c1: int


@dataclass(frozen=True)
class FreeRegion:
    """SLAM: free every cell of the rectangle rows r0..r1, cols c0..c1 (inclusive)."""

    TYPE: ClassVar[str] = "map.free_region"
    r0: int
    c0: int
    r1: int
    c1: int


@dataclass(frozen=True)
class HeadsetMapper:
    """SLAM: switch the AR headset's map builder on or off."""

    TYPE: ClassVar[str] = "headset.mapper"
    on: bool


@dataclass(frozen=True)
class CorrectPose:
    """SLAM: the supervisor corrects the robot pose unasked (map frame)."""

    TYPE: ClassVar[str] = "robot.correct_pose"
    x: float
    y: float
    theta: float


InterventionBody = DeletePieces | SetCells | DrawLine | FreeRegion | HeadsetMapper | CorrectPose
