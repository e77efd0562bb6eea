"""Autonomous orchestration: compatibility -> TBR (commit every proposal) -> trim -> fill."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.compatibility import Compatibility
from agents.puzzle.pieces import FloatArray
from agents.puzzle.tbr import TreeReconstruction
from agents.puzzle.trimming import TrimFrame, apply_frame, fill, trim_frame

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class SolverOptions:
    """Switches for the improvements over the paper (all on by default)."""

    frame_constraint: bool = True
    best_buddies_first: bool = True


@dataclass(frozen=True)
class Solution:
    """``grid[y, x]``: shuffled piece id in the cell; ``turns[y, x]``: its quarter turns."""

    grid: IntArray
    turns: IntArray
    frame: TrimFrame
    merges: int
    clusters_left: int
    timings: dict[str, float] = field(default_factory=dict)


def reconstruct(
    compat: Compatibility, rows: int, cols: int, options: SolverOptions = SolverOptions()
) -> TreeReconstruction:
    tbr = TreeReconstruction(
        compat,
        frame=(rows, cols) if options.frame_constraint else None,
        best_buddies_first=options.best_buddies_first,
    )
    tbr.run()
    return tbr


def finish(tbr: TreeReconstruction, rows: int, cols: int) -> Solution:
    """Trim the largest cluster to the frame and fill the holes with everything else."""
    ids = tbr.cluster_ids()
    main = tbr.layout(ids[0])
    frame = trim_frame(main, rows, cols)
    grid, turns, trimmed = apply_frame(main, frame, rows, cols)
    pool = trimmed + [int(p) for c in ids[1:] for p in tbr.layout(c)[:, 0]]
    grid, turns = fill(tbr.compatibility, grid, turns, pool)
    merges = sum(1 for s in range(len(tbr.edges)) if tbr.status(s) == 1)
    return Solution(grid, turns, frame, merges, len(ids))


def solve(
    pieces: FloatArray, rows: int, cols: int, options: SolverOptions = SolverOptions()
) -> Solution:
    compat = Compatibility.from_pieces(pieces)
    tbr = reconstruct(compat, rows, cols, options)
    return finish(tbr, rows, cols)
