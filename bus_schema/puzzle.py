"""Event kinds of the puzzle application (paper: "JISA in Automated Puzzle
Reconstruction").

Piece ids are the shuffled ids the solver sees; a layout row is
`(cluster, piece, y, x, turns)` in the cluster's local coordinates, turns as
`numpy.rot90` counts. Only the simulated supervisor subscribes to `puzzle.truth`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .registry import Event, event_kind
from .types import Array, ArraySpec

PIECES = ArraySpec(dtypes=("|u1",), ndim=(4,), max_elements=1 << 26)
IDS = ArraySpec(dtypes=("<i8",), ndim=(1,), max_elements=1 << 20)
LAYOUT = ArraySpec(dtypes=("<i4",), ndim=(2,), max_elements=1 << 22)
GRID = ArraySpec(dtypes=("<i8",), ndim=(2,), max_elements=1 << 22)


@event_kind("puzzle.task")
@dataclass(frozen=True)
class PuzzleTask(Event):
    """A shuffled puzzle for agent `target`: pieces (N, P, P, C) uint8, and the only
    thing known of the result, its rows and columns."""

    target: str
    name: str
    rows: int
    cols: int
    pieces: Array(PIECES)  # type: ignore[valid-type]


@event_kind("puzzle.truth")
@dataclass(frozen=True)
class PuzzleTruth(Event):
    """Ground truth for the simulated supervisor: shuffled piece k is original piece
    `origin[k]` (row-major) turned by `turns[k]` quarter turns."""

    target: str
    rows: int
    cols: int
    origin: Array(IDS)  # type: ignore[valid-type]
    turns: Array(IDS)  # type: ignore[valid-type]


@event_kind("puzzle.clusters")
@dataclass(frozen=True)
class PuzzleClusters(Event):
    """The agent's forest after a step: one row `(cluster, piece, y, x, turns)` per
    piece; `completion` is the largest cluster's share of all pieces."""

    phase: str
    merges: int
    completion: float
    layout: Array(LAYOUT)  # type: ignore[valid-type]


@event_kind("puzzle.solved")
@dataclass(frozen=True)
class PuzzleSolved(Event):
    """The final solution: `grid[y, x]` shuffled piece id (-1 = empty), `turns[y, x]`
    its quarter turns; `frame` the trim frame used as (y, x, height, width, turns)."""

    grid: Array(GRID)  # type: ignore[valid-type]
    turns: Array(GRID)  # type: ignore[valid-type]
    frame: tuple[int, int, int, int, int]
    merges: int
    requests: int


def single_side(part: Any) -> int | None:
    """The side (0 or 1) of a `merge_approval` request's `arrays.part` that is a single
    piece while the other side is several: the piece the merge moves, which an edit may
    place elsewhere (`is_placement`). None for any other merge (two single pieces, two
    clusters)."""
    sizes = [int(np.count_nonzero(np.asarray(part) == side)) for side in (0, 1)]
    return sizes.index(1) if min(sizes) == 1 and max(sizes) > 1 else None


def is_placement(edit: Any) -> bool:
    """Whether a `help.response` edit is a piece's cell, `{y, x, turns}`: integers, turns
    0..3. It is the edit answer of a `merge_approval` whose one part is a single piece:
    the cell (in the request's `arrays.layout` frame) and turns where that piece goes
    instead of the proposed place."""
    return isinstance(edit, dict) and set(edit) == {"y", "x", "turns"} and \
        all(type(v) is int for v in edit.values()) and edit["turns"] in range(4)
