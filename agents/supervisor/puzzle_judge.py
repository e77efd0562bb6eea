"""What the simulated supervisor knows about a puzzle: the ground truth, and from it
whether two pieces sit right relative to each other, which pieces of a cluster are
misplaced, and where the trim frame belongs.

A cluster row `(piece, y, x, t)` shows original piece `o` at original cell `(r, c)`,
turned by `q` quarter turns. If the cluster is assembled right, the whole image has
been turned by `q` and shifted: `(y, x) = turn(r, c, q) + offset`. Pieces that agree on
`(q, offset)` are consistent with each other; the largest such group is what a person
looking at the cluster would call the correct part.

A person judges by what they see, not by piece identity: pieces that are
pixel-identical (flat sky, a black background), or identical to a turned copy of
themselves, are interchangeable. So each shown piece has a set of candidate
`(original, turns)` explanations, every one with the same pixels, and two pieces are
consistent when some pair of their explanations implies the same pose.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.puzzle.tbr import turn_coords
from bus_schema.puzzle import single_side

Pose = tuple[int, int, int]


@dataclass(frozen=True)
class Truth:
    rows: int
    cols: int
    origin: np.ndarray[Any, Any]
    turns: np.ndarray[Any, Any]
    #: piece -> every (original, turns) whose pixels equal what the piece shows
    explanations: tuple[tuple[tuple[int, int], ...], ...] = field(default=())

    @staticmethod
    def with_pieces(rows: int, cols: int, origin: np.ndarray[Any, Any],
                    turns: np.ndarray[Any, Any], pieces: np.ndarray[Any, Any]) -> Truth:
        """Truth that knows which pieces look alike (from the shuffled pixels)."""
        n = len(origin)
        original = np.empty_like(pieces)
        for k in range(n):
            original[int(origin[k])] = np.rot90(pieces[k], -int(turns[k]))
        looks: dict[bytes, list[tuple[int, int]]] = {}
        for o in range(n):
            for t in range(4):
                key = hashlib.sha1(np.ascontiguousarray(np.rot90(original[o], t)).tobytes())
                looks.setdefault(key.digest(), []).append((o, t))
        expl = tuple(tuple(sorted(set(looks[hashlib.sha1(
            np.ascontiguousarray(pieces[k]).tobytes()).digest()]))) for k in range(n))
        return Truth(rows, cols, origin, turns, expl)

    def _explanations(self, piece: int) -> tuple[tuple[int, int], ...]:
        if self.explanations:
            return self.explanations[piece]
        return ((int(self.origin[piece]), int(self.turns[piece])),)

    def poses(self, piece: int, y: int, x: int, t: int) -> set[Pose]:
        """Every (q, offset_y, offset_x) the piece could imply for its whole cluster."""
        out = set()
        for o, tau in self._explanations(piece):
            r, c = divmod(o, self.cols)
            q = (tau + t) % 4
            ty, tx = turn_coords(r, c, q)
            out.add((q, y - ty, x - tx))
        return out

    def pair_correct(self, layout: np.ndarray[Any, Any], a: int, b: int) -> bool:
        rows = {int(r[0]): r for r in layout}
        pa, pb = rows[a], rows[b]
        return bool(self.poses(a, int(pa[1]), int(pa[2]), int(pa[3])) &
                    self.poses(b, int(pb[1]), int(pb[2]), int(pb[3])))

    def merge_correct(self, layout: np.ndarray[Any, Any], part: np.ndarray[Any, Any]) -> bool:
        """Whether a temporary merge is right as a person sees it in the merged cluster:
        the part that was cluster A and the part that was cluster B (`part` 0 or 1 per
        layout row) continue each other, i.e. some pose is among the best-supported poses
        of both parts. Misplaced pieces already inside A or B do not decide; a piece that
        fits its partner but puts the other cluster in the wrong place does."""
        part = np.asarray(part)
        best: list[set[Pose]] = []
        for side in (0, 1):
            votes, _ = self._votes(np.asarray(layout)[part == side])
            if not votes:
                return False
            top = max(votes.values())
            best.append({k for k, v in votes.items() if v == top})
        return bool(best[0] & best[1])

    def place_single(self, layout: np.ndarray[Any, Any], part: np.ndarray[Any, Any]
                     ) -> dict[str, int] | None:
        """Where a person would put the single piece of a temporary merge instead: the
        cell (and turns) that the piece, or a piece that looks the same, has in the true
        image as the other part's best-supported pose places it, when that cell is free
        and next to the other part. None when one part is not a single piece or no such
        cell exists (the person can only decline). Cells are in `layout`'s frame and
        may lie outside its bounding box (negative, or past its end)."""
        layout, part = np.asarray(layout), np.asarray(part)
        side = single_side(part)
        if side is None:
            return None
        piece = int(layout[part == side][0, 0])
        rest = layout[part != side]
        q, oy, ox = self.best_pose(rest)
        taken = {(int(y), int(x)) for y, x in rest[:, 1:3]}
        for o, tau in self._explanations(piece):
            r, c = divmod(o, self.cols)
            ty, tx = turn_coords(r, c, q)
            y, x = ty + oy, tx + ox
            if (y, x) not in taken and any((y + dy, x + dx) in taken for dy, dx in
                                           ((-1, 0), (1, 0), (0, -1), (0, 1))):
                return {"y": y, "x": x, "turns": (q - tau) % 4}
        return None

    def _votes(self, layout: np.ndarray[Any, Any]) -> tuple[Counter[Pose], list[set[Pose]]]:
        sets = [self.poses(int(p), int(y), int(x), int(t)) for p, y, x, t in layout[:, :4]]
        votes: Counter[Pose] = Counter()
        for s in sets:
            votes.update(s)
        return votes, sets

    def best_pose(self, layout: np.ndarray[Any, Any]) -> Pose:
        votes, _ = self._votes(layout)
        return min(votes, key=lambda k: (-votes[k], k))

    def misplaced(self, layout: np.ndarray[Any, Any]) -> list[int]:
        """Pieces of a cluster that fit nowhere in its largest consistent group (ties:
        the smallest pose wins, so the answer is deterministic)."""
        if len(layout) < 2:
            return []
        votes, sets = self._votes(layout)
        best = min(votes, key=lambda k: (-votes[k], k))
        return sorted(int(row[0]) for row, s in zip(layout, sets, strict=True) if best not in s)

    def best_frame(self, layout: np.ndarray[Any, Any]) -> dict[str, int]:
        """The frame over `layout` that holds the image where its largest consistent
        group says it is: top-left (y, x) and turns (0 or 1; a half turn is the same
        solution for the metrics)."""
        q, oy, ox = self.best_pose(layout)
        corners = [turn_coords(r, c, q) for r, c in ((0, 0), (0, self.cols - 1),
                                                      (self.rows - 1, 0),
                                                      (self.rows - 1, self.cols - 1))]
        return {"y": min(cy for cy, _ in corners) + oy, "x": min(cx for _, cx in corners) + ox,
                "turns": q % 2}
