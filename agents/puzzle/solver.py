"""Autonomous orchestration: compatibility -> TBR (commit every proposal) -> trim -> fill."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.compatibility import Compatibility
from agents.puzzle.pieces import FloatArray
from agents.puzzle.tbr import EdgeStatus, TreeReconstruction
from agents.puzzle.trimming import (
    TrimFrame,
    apply_frame,
    fill,
    fill_clusters,
    piece_confidence,
    solution_cost,
    trim_frames,
)

IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class SolverOptions:
    """Switches for the changes to the paper's method; the defaults are the best measured
    combination on the scikit-image photographs (see docs/puzzle.md for each effect)."""

    #: Exact 0 / 0 ties of the normalised MGC (flat pieces) count as ambiguous.
    ambiguous_ties: bool = True
    #: Gallagher's constrained MST: no cluster may outgrow the image (either orientation).
    frame_constraint: bool = True
    #: Best-buddy edges first (Paikin & Tal 2015). Measured: slightly worse here.
    best_buddies_first: bool = False
    #: Drop the frame constraint when it blocks every remaining merge.
    relax_frame: bool = True
    #: Re-queue merges at the median score of the other pairs they join. Measured: worse.
    merge_support: bool = False
    #: Trim frames tried (most pieces inside first); each is filled and the completed
    #: grid with the lowest solution_cost wins. 1 = the paper's single trim frame.
    trim_candidates: int = 8
    #: Only frames holding as many pieces as the best one compete (cost breaks ties).
    trim_ties_only: bool = True
    #: The trim frame holds the most piece confidence instead of the most pieces.
    trim_by_confidence: bool = True
    #: Place the clusters the TBR left over whole into the holes before piece filling.
    #: Measured: no change with relax_frame (the default), +2.8 neighbour without it.
    fill_clusters: bool = False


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
        relax_frame=options.relax_frame,
        merge_support=options.merge_support,
    )
    tbr.run()
    return tbr


def complete(
    tbr: TreeReconstruction, rows: int, cols: int, frame: TrimFrame, whole_clusters: bool = False
) -> tuple[IntArray, IntArray]:
    """Trim the largest cluster to ``frame`` and fill the holes with all other pieces
    (with ``whole_clusters``, the other clusters are placed as blocks first)."""
    ids = tbr.cluster_ids()
    main = tbr.layout(ids[0])
    grid, turns, trimmed = apply_frame(main, frame, rows, cols)
    others = [tbr.layout(c) for c in ids[1:]]
    if whole_clusters:
        grid, turns, loose = fill_clusters(tbr.compatibility, grid, turns, others)
    else:
        loose = [int(p) for lay in others for p in lay[:, 0]]
    return fill(tbr.compatibility, grid, turns, trimmed + loose)


def finish(
    tbr: TreeReconstruction,
    rows: int,
    cols: int,
    trim_candidates: int = 1,
    trim_ties_only: bool = True,
    trim_by_confidence: bool = False,
    whole_clusters: bool = False,
) -> Solution:
    """Trim and fill; with several candidate frames keep the lowest-cost completion."""
    ids = tbr.cluster_ids()
    weights = piece_confidence(tbr.compatibility) if trim_by_confidence else None
    frames = trim_frames(tbr.layout(ids[0]), rows, cols, trim_candidates, weights)
    if trim_ties_only:
        frames = [f for f in frames if f.score == frames[0].score]
    best: tuple[float, int] | None = None
    results = []
    for k, frame in enumerate(frames):
        grid, turns = complete(tbr, rows, cols, frame, whole_clusters)
        results.append((grid, turns))
        cost = solution_cost(tbr.compatibility, grid, turns)
        if best is None or cost < best[0]:
            best = (cost, k)
    assert best is not None
    grid, turns = results[best[1]]
    merges = tbr.count(EdgeStatus.USED)
    return Solution(grid, turns, frames[best[1]], merges, len(ids))


def solve(
    pieces: FloatArray, rows: int, cols: int, options: SolverOptions = SolverOptions()
) -> Solution:
    compat = Compatibility.from_pieces(pieces, ambiguous_ties=options.ambiguous_ties)
    tbr = reconstruct(compat, rows, cols, options)
    return finish(
        tbr,
        rows,
        cols,
        options.trim_candidates,
        options.trim_ties_only,
        options.trim_by_confidence,
        options.fill_clusters,
    )
