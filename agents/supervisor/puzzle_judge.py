"""What the simulated supervisor knows about a puzzle: the ground truth, and from it
whether two pieces sit right relative to each other, which pieces of a cluster are
misplaced, and where the trim frame belongs.

A cluster row `(piece, y, x, t)` shows original piece `origin[piece]`, at original cell
`(r, c)`, turned by `q = (turns[piece] + t) % 4`. If the cluster is assembled right, the
whole image has been turned by `q` and shifted: `(y, x) = turn(r, c, q) + offset`. Pieces
that agree on `(q, offset)` are consistent with each other; the largest such group is
what a person looking at the cluster would call the correct part.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.puzzle.tbr import turn_coords


@dataclass(frozen=True)
class Truth:
    rows: int
    cols: int
    origin: np.ndarray[Any, Any]
    turns: np.ndarray[Any, Any]

    def pose(self, piece: int, y: int, x: int, t: int) -> tuple[int, int, int]:
        """(q, offset_y, offset_x) the piece implies for its whole cluster."""
        r, c = divmod(int(self.origin[piece]), self.cols)
        q = (int(self.turns[piece]) + t) % 4
        ty, tx = turn_coords(r, c, q)
        return q, y - ty, x - tx

    def pair_correct(self, layout: np.ndarray[Any, Any], a: int, b: int) -> bool:
        rows = {int(r[0]): r for r in layout}
        pa, pb = rows[a], rows[b]
        return self.pose(a, int(pa[1]), int(pa[2]), int(pa[3])) == \
            self.pose(b, int(pb[1]), int(pb[2]), int(pb[3]))

    def groups(self, layout: np.ndarray[Any, Any]) -> Counter[tuple[int, int, int]]:
        return Counter(self.pose(int(p), int(y), int(x), int(t)) for p, y, x, t in
                       layout[:, :4])

    def misplaced(self, layout: np.ndarray[Any, Any]) -> list[int]:
        """Pieces of a cluster that are not in its largest consistent group (ties: the
        smallest pose wins, so the answer is deterministic)."""
        if len(layout) < 2:
            return []
        counts = self.groups(layout)
        best = min(counts, key=lambda k: (-counts[k], k))
        return sorted(int(p) for p, y, x, t in layout[:, :4]
                      if self.pose(int(p), int(y), int(x), int(t)) != best)

    def best_frame(self, layout: np.ndarray[Any, Any]) -> dict[str, int]:
        """The frame over `layout` that holds the image where its largest consistent
        group says it is: top-left (y, x) and turns (0 or 1; a half turn is the same
        solution for the metrics)."""
        counts = self.groups(layout)
        q, oy, ox = min(counts, key=lambda k: (-counts[k], k))
        corners = [turn_coords(r, c, q) for r, c in ((0, 0), (0, self.cols - 1),
                                                      (self.rows - 1, 0),
                                                      (self.rows - 1, self.cols - 1))]
        return {"y": min(cy for cy, _ in corners) + oy, "x": min(cx for _, cx in corners) + ox,
                "turns": q % 2}
