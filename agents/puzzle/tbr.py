"""Tree-based reconstruction (TBR) as a step-wise state machine.

Theory of operation (paper, "Tree-based Reconstruction"; Gallagher 2012,
Zanoci & Andress 2016). Pieces are vertices, pairings of edge sides are graph
edges weighted by their normalised MGC. Kruskal's algorithm takes the edges in
ascending weight; a disjoint-set forest records, per forest (cluster), the local
grid coordinates and quarter turns of its pieces. An edge whose pieces already
share a cluster, or whose merge would make two pieces overlap, goes to
``e_unused``. Otherwise the merge is *proposed*; the caller then *commits* it
(autonomous mode always does) or *rejects* it, which deletes the edge for good
(the SC interaction handler's "decline"). The supervisor's SA interventions
map to :meth:`TreeReconstruction.delete_pieces` (the pieces become singleton
forests and the edges in ``e_unused`` that touch them are queued again, so they
reconnect through their edges) and :meth:`TreeReconstruction.undo` (split the
last committed merge again and delete its edge).

States and commands::

    idle --propose()--> proposing --commit()--> idle
                                  --reject()--> idle
    idle --undo() / delete_pieces()--> idle
    propose() returns None when no candidate edge is left (is_complete() tells
    whether the assembly is one cluster).

Everything is deterministic: the candidate order is a total order on
``(tier, score, edge id)``, clusters and pieces are plain ints, no RNG, no clock.

Improvements over the paper, each optional (see docs): ``frame`` rejects merges
whose bounding box cannot fit the known image size in either orientation;
``best_buddies_first`` takes edges whose two sides are each other's best match
before all others (Paikin & Tal 2015). With ``relax_frame`` the frame constraint
is dropped once no candidate edge can merge within it (undo history is cleared then).
"""

from __future__ import annotations

import hashlib
import heapq
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.compatibility import Compatibility
from agents.puzzle.errors import ProposalError

IntArray = NDArray[np.int64]

#: Grid step of each direction, same numbering as piece sides (0 up, 1 left, 2 down, 3 right).
STEP: tuple[tuple[int, int], ...] = ((-1, 0), (0, -1), (1, 0), (0, 1))

#: Partners per edge side in the first batch of candidate edges; later batches
#: double it, when the queue runs dry before the assembly is complete.
FIRST_BATCH = 8


def turn_coords(y: int, x: int, turns: int) -> tuple[int, int]:
    """Grid coordinates after turning a whole cluster ``turns`` quarter turns counter-clockwise."""
    for _ in range(turns % 4):
        y, x = -x, y
    return y, x


class EdgeStatus(IntEnum):
    PENDING = 0
    USED = 1  # merged two clusters: an edge of the spanning forest
    UNUSED = 2  # in e_unused: same cluster, overlap, or outside the frame
    DELETED = 3  # rejected (declined) or undone


@dataclass(frozen=True)
class Edge:
    """A candidate edge: side ``side_a`` of ``piece_a`` touches side ``side_b`` of ``piece_b``."""

    id: int
    piece_a: int
    side_a: int
    piece_b: int
    side_b: int
    score: float
    best_buddy: bool


@dataclass(frozen=True)
class MergeProposal:
    """A merge of two clusters through ``edge``, not applied yet.

    The cluster ``moved`` is turned by ``turns`` quarter turns and shifted by
    ``(dy, dx)`` into the frame of the other one; :meth:`TreeReconstruction.
    proposal_layout` gives the resulting temporary cluster layout.
    """

    edge: Edge
    cluster_a: int
    cluster_b: int
    moved: int
    turns: int
    dy: int
    dx: int
    serial: int

    @property
    def pieces(self) -> tuple[int, int]:
        return self.edge.piece_a, self.edge.piece_b


class _Cluster:
    """One forest: piece -> (y, x, turns) and the inverse cell map."""

    __slots__ = ("cells", "pieces")

    def __init__(self) -> None:
        self.pieces: dict[int, tuple[int, int, int]] = {}
        self.cells: dict[tuple[int, int], int] = {}

    def add(self, piece: int, y: int, x: int, turns: int) -> None:
        self.pieces[piece] = (y, x, turns)
        self.cells[(y, x)] = piece

    def bbox(self) -> tuple[int, int, int, int]:
        ys = [p[0] for p in self.pieces.values()]
        xs = [p[1] for p in self.pieces.values()]
        return min(ys), min(xs), max(ys), max(xs)


@dataclass(frozen=True)
class _Commit:
    edge_id: int
    kept: int
    moved: int
    moved_before: tuple[tuple[int, int, int, int], ...]  # (piece, y, x, turns)
    bbox_kept: tuple[int, int, int, int]
    bbox_moved: tuple[int, int, int, int]
    unused_mark: int


class TreeReconstruction:
    """Kruskal over the candidate edges of a :class:`Compatibility`, one step at a time."""

    def __init__(
        self,
        compatibility: Compatibility,
        *,
        frame: tuple[int, int] | None = None,
        best_buddies_first: bool = False,
        relax_frame: bool = True,
        merge_support: bool = True,
        first_batch: int = FIRST_BATCH,
    ) -> None:
        self.compatibility = compatibility
        self.n_pieces = compatibility.n_pieces
        self.frame = frame
        self.frame_active = frame is not None
        self.relax_frame = relax_frame
        self.support_active = merge_support
        self.best_buddies_first = best_buddies_first
        n = self.n_pieces
        self._clusters: dict[int, _Cluster] = {}
        self._bbox: dict[int, tuple[int, int, int, int]] = {}
        self._cluster_of: list[int] = list(range(n))
        for piece in range(n):
            c = _Cluster()
            c.add(piece, 0, 0, 0)
            self._clusters[piece] = c
            self._bbox[piece] = (0, 0, 0, 0)
        # The candidate edges, by id: edge sides, normalised score, best-buddy flag, status.
        self._side_a: list[int] = []
        self._side_b: list[int] = []
        self._score: list[float] = []
        self._buddy: list[bool] = []
        self._status: list[EdgeStatus] = []
        self._seen: IntArray = np.empty(0, dtype=np.int64)
        self._heap: list[tuple[int, float, int]] = []
        self.e_unused: list[int] = []
        self._history: list[_Commit] = []
        self._pending: MergeProposal | None = None
        self._serial = 0
        self._batch_start = 0
        self._batch_size = first_batch
        self._max_partners = int(compatibility.ranked.shape[1])
        self._add_batch()

    # ------------------------------------------------------------------ queue
    def _add_batch(self) -> bool:
        """Queue the next batch of nearest partners; False when there are none left."""
        if self._batch_start >= min(4 * self.n_pieces - 4, self._max_partners):
            return False
        size = min(self._batch_size, self._max_partners - self._batch_start)
        e, f = self.compatibility.nearest(size, self._batch_start)
        self._batch_start += size
        self._batch_size *= 2
        lo, hi = np.minimum(e, f), np.maximum(e, f)
        pairs = np.unique(np.stack([lo, hi], axis=1), axis=0)
        if pairs.size == 0:
            return False
        scores = self.compatibility.normalised(pairs[:, 0], pairs[:, 1])
        buddies = self.compatibility.best_buddies(pairs[:, 0], pairs[:, 1])
        tier = (
            (~buddies).astype(np.int64)
            if self.best_buddies_first
            else np.zeros(len(pairs), np.int64)
        )
        keys = pairs[:, 0] * (4 * self.n_pieces) + pairs[:, 1]
        fresh = ~np.isin(keys, self._seen)
        if not fresh.any():
            return False
        self._seen = np.union1d(self._seen, keys[fresh])
        pairs, scores, buddies, tier = pairs[fresh], scores[fresh], buddies[fresh], tier[fresh]
        order = np.lexsort((pairs[:, 1], pairs[:, 0], scores, tier))
        first = len(self._side_a)
        ids = range(first, first + len(order))
        self._side_a.extend(pairs[order, 0].tolist())
        self._side_b.extend(pairs[order, 1].tolist())
        self._score.extend(scores[order].astype(np.float64).tolist())
        self._buddy.extend(buddies[order].tolist())
        self._status.extend([EdgeStatus.PENDING] * len(order))
        self._heap.extend(zip(tier[order].tolist(), self._score[first:], ids, strict=True))
        heapq.heapify(self._heap)
        return True

    def edge(self, edge_id: int) -> Edge:
        """The candidate edge with this id."""
        a, b = self._side_a[edge_id], self._side_b[edge_id]
        return Edge(
            edge_id, a // 4, a % 4, b // 4, b % 4, self._score[edge_id], self._buddy[edge_id]
        )

    def _touches(self, edge_id: int, pieces: set[int]) -> bool:
        return self._side_a[edge_id] // 4 in pieces or self._side_b[edge_id] // 4 in pieces

    def _pop(self) -> tuple[Edge, int, float] | None:
        """The next pending edge with the tier and score it was queued with."""
        while True:
            while self._heap:
                tier, priority, edge_id = heapq.heappop(self._heap)
                if self._status[edge_id] != EdgeStatus.PENDING:
                    continue
                cluster_of = self._cluster_of
                if cluster_of[self._side_a[edge_id] // 4] == cluster_of[self._side_b[edge_id] // 4]:
                    # Both pieces already in one forest: straight to E_unused (fast path).
                    self._status[edge_id] = EdgeStatus.UNUSED
                    self.e_unused.append(edge_id)
                    continue
                return self.edge(edge_id), tier, priority
            if self.is_complete():
                return None
            if self.frame_active and self.relax_frame:
                # Constrained MST is stuck: the remaining clusters cannot merge within the
                # frame (usually one misplaced piece widened a cluster). Finish without
                # the frame and leave the overhang to trimming, as the paper does.
                self.frame_active = False
                again, self.e_unused = self.e_unused, []
                self._requeue(again)
                self._history.clear()
                continue
            if not self._add_batch():
                return None

    # ------------------------------------------------------------------ queries
    def is_complete(self) -> bool:
        """All pieces in one cluster."""
        return len(self._clusters) == 1

    @property
    def edges(self) -> tuple[Edge, ...]:
        return tuple(self.edge(i) for i in range(len(self._status)))

    def count(self, status: EdgeStatus) -> int:
        """Number of candidate edges with this status."""
        return sum(1 for s in self._status if s == status)

    def status(self, edge_id: int) -> EdgeStatus:
        return self._status[edge_id]

    def cluster_of(self, piece: int) -> int:
        return self._cluster_of[piece]

    def cluster_ids(self) -> list[int]:
        """Cluster ids, largest cluster first (ties: smaller id first)."""
        return sorted(self._clusters, key=lambda c: (-len(self._clusters[c].pieces), c))

    def cluster_size(self, cluster: int) -> int:
        """Number of pieces in a cluster."""
        return len(self._clusters[cluster].pieces)

    def placement(self, piece: int) -> tuple[int, int, int, int]:
        """``(cluster, y, x, turns)`` of a piece in its cluster's local frame."""
        cid = self._cluster_of[piece]
        y, x, t = self._clusters[cid].pieces[piece]
        return cid, y, x, t

    def layout(self, cluster: int) -> IntArray:
        """Rows ``(piece, y, x, turns)`` sorted by piece, shifted so the bounding box is at 0."""
        c = self._clusters[cluster]
        rows = sorted((p, y, x, t) for p, (y, x, t) in c.pieces.items())
        arr = np.array(rows, dtype=np.int64).reshape(-1, 4)
        arr[:, 1] -= arr[:, 1].min()
        arr[:, 2] -= arr[:, 2].min()
        return arr

    def layouts(self) -> list[IntArray]:
        """Layouts of all clusters, largest first."""
        return [self.layout(c) for c in self.cluster_ids()]

    def digest(self) -> str:
        """SHA-256 (hex) of all cluster layouts and edge statuses: equal states, equal digests."""
        h = hashlib.sha256()
        for cid in sorted(self._clusters):
            h.update(np.int64(cid).tobytes())
            h.update(self.layout(cid).tobytes())
        h.update(np.asarray(self._status, dtype=np.int8).tobytes())
        return h.hexdigest()

    # ------------------------------------------------------------------ proposals
    def _attach(
        self, fixed_piece: int, fixed_side: int, moving_piece: int, moving_side: int
    ) -> tuple[int, int, int]:
        """(turns, dy, dx) that put ``moving_piece``'s cluster against ``fixed_piece``."""
        fy, fx, ft = self._clusters[self._cluster_of[fixed_piece]].pieces[fixed_piece]
        direction = (fixed_side + ft) % 4
        ty, tx = fy + STEP[direction][0], fx + STEP[direction][1]
        target_turns = (direction + 2 - moving_side) % 4
        my, mx, mt = self._clusters[self._cluster_of[moving_piece]].pieces[moving_piece]
        turns = (target_turns - mt) % 4
        ry, rx = turn_coords(my, mx, turns)
        return turns, ty - ry, tx - rx

    def _fits_frame(self, bbox: tuple[int, int, int, int]) -> bool:
        if self.frame is None or not self.frame_active:
            return True
        h, w = bbox[2] - bbox[0] + 1, bbox[3] - bbox[1] + 1
        rows, cols = self.frame
        return (h <= rows and w <= cols) or (h <= cols and w <= rows)

    def _moved_bbox(self, cid: int, turns: int, dy: int, dx: int) -> tuple[int, int, int, int]:
        y0, x0, y1, x1 = self._bbox[cid]
        corners = [turn_coords(y, x, turns) for y, x in ((y0, x0), (y1, x1))]
        ys = [c[0] + dy for c in corners]
        xs = [c[1] + dx for c in corners]
        return min(ys), min(xs), max(ys), max(xs)

    def _try(self, edge: Edge, priority: float) -> MergeProposal | float | None:
        """The merge through ``edge``; None if impossible; a float (a later priority)
        if the merge's support is worse than the priority it was taken at."""
        ca, cb = self._cluster_of[edge.piece_a], self._cluster_of[edge.piece_b]
        if ca == cb:
            return None
        size_a, size_b = len(self._clusters[ca].pieces), len(self._clusters[cb].pieces)
        # Move the smaller cluster (union by size); ties move the larger id.
        if (size_b, -cb) <= (size_a, -ca):
            moved, kept = cb, ca
            turns, dy, dx = self._attach(edge.piece_a, edge.side_a, edge.piece_b, edge.side_b)
        else:
            moved, kept = ca, cb
            turns, dy, dx = self._attach(edge.piece_b, edge.side_b, edge.piece_a, edge.side_a)
        mb = self._moved_bbox(moved, turns, dy, dx)
        kb = self._bbox[kept]
        merged = (min(mb[0], kb[0]), min(mb[1], kb[1]), max(mb[2], kb[2]), max(mb[3], kb[3]))
        if not self._fits_frame(merged):
            return None
        kc = self._clusters[kept]
        cells = kc.cells
        new_e: list[int] = []
        new_f: list[int] = []
        for q, (y, x, t) in self._clusters[moved].pieces.items():
            ry, rx = turn_coords(y, x, turns)
            ny, nx = ry + dy, rx + dx
            if (ny, nx) in cells:
                return None
            if self.support_active:
                tq = (t + turns) % 4
                for d, (sy, sx) in enumerate(STEP):
                    other = cells.get((ny + sy, nx + sx))
                    if other is not None:
                        new_e.append(4 * q + (d - tq) % 4)
                        new_f.append(4 * other + (d + 2 - kc.pieces[other][2]) % 4)
        if len(new_e) > 1:
            support = self._support(edge, new_e, new_f)
            if support > max(priority, 1.0) * (1.0 + 1e-6):
                return support
        self._serial += 1
        return MergeProposal(edge, ca, cb, moved, turns, dy, dx, self._serial)

    def _support(self, edge: Edge, new_e: list[int], new_f: list[int]) -> float:
        """Merge support: median normalised score of the *other* pairs the merge makes adjacent.

        A wrong merge of two clusters usually makes other pairs adjacent that fit far
        worse than the edge (normalised scores of 10 to 1000); a right one makes pairs
        that fit about as well as the edge. The merge is then queued again at this
        score instead of the edge's, so that better-supported merges go first.
        """
        own = {4 * edge.piece_a + edge.side_a, 4 * edge.piece_b + edge.side_b}
        keep = [k for k in range(len(new_e)) if new_e[k] not in own and new_f[k] not in own]
        if not keep:
            return 0.0
        e = np.array([new_e[k] for k in keep], dtype=np.int64)
        f = np.array([new_f[k] for k in keep], dtype=np.int64)
        return float(np.median(self.compatibility.normalised(e, f)))

    def propose(self) -> MergeProposal | None:
        """Take candidate edges in order until one can merge two clusters; propose that merge.

        Edges that cannot (same cluster, overlap, frame) go to ``e_unused``.
        Returns None when no candidate edge is left.
        """
        if self._pending is not None:
            raise ProposalError("a merge is already proposed: commit or reject it first")
        while True:
            popped = self._pop()
            if popped is None:
                return None
            edge, tier, priority = popped
            proposal = self._try(edge, priority)
            if isinstance(proposal, float):
                # Deferred: same tier, queued again at its support score.
                heapq.heappush(self._heap, (tier, proposal, edge.id))
                continue
            if proposal is None:
                self._status[edge.id] = EdgeStatus.UNUSED
                self.e_unused.append(edge.id)
                continue
            self._pending = proposal
            return proposal

    @property
    def pending(self) -> MergeProposal | None:
        return self._pending

    def _check(self, proposal: MergeProposal) -> None:
        if self._pending is None or proposal.serial != self._pending.serial:
            raise ProposalError("this merge is not the one currently proposed")

    def proposal_layout(self, proposal: MergeProposal) -> IntArray:
        """The temporary cluster the proposal would create, as :meth:`layout` rows."""
        kept = proposal.cluster_b if proposal.moved == proposal.cluster_a else proposal.cluster_a
        rows = [(p, y, x, t) for p, (y, x, t) in self._clusters[kept].pieces.items()]
        for p, (y, x, t) in self._clusters[proposal.moved].pieces.items():
            ry, rx = turn_coords(y, x, proposal.turns)
            rows.append((p, ry + proposal.dy, rx + proposal.dx, (t + proposal.turns) % 4))
        arr = np.array(sorted(rows), dtype=np.int64)
        arr[:, 1] -= arr[:, 1].min()
        arr[:, 2] -= arr[:, 2].min()
        return arr

    def seam(self, proposal: MergeProposal) -> list[tuple[int, int, int, int, int]]:
        """Adjacent pairs the proposed merge creates across its seam, as ``(p, q, dy, dx, dt)``:
        ``p`` of the kept cluster, ``q`` of the moved one, and where ``q`` sits and how it
        is turned in ``p``'s own frame (offset ``(dy, dx)`` and ``dt`` quarter turns)."""
        kept = proposal.cluster_b if proposal.moved == proposal.cluster_a else proposal.cluster_a
        kc = self._clusters[kept]
        out: list[tuple[int, int, int, int, int]] = []
        for q, (y, x, t) in self._clusters[proposal.moved].pieces.items():
            ry, rx = turn_coords(y, x, proposal.turns)
            qy, qx, tq = ry + proposal.dy, rx + proposal.dx, (t + proposal.turns) % 4
            for sy, sx in STEP:
                other = kc.cells.get((qy + sy, qx + sx))
                if other is None:
                    continue
                py, px, tp = kc.pieces[other]
                vy, vx = turn_coords(qy - py, qx - px, -tp % 4)
                out.append((other, q, vy, vx, (tq - tp) % 4))
        return sorted(out)

    def commit(self, proposal: MergeProposal) -> int:
        """Apply the proposed merge; returns the id of the merged cluster."""
        self._check(proposal)
        self._pending = None
        moved = proposal.moved
        kept = proposal.cluster_b if moved == proposal.cluster_a else proposal.cluster_a
        mc, kc = self._clusters.pop(moved), self._clusters[kept]
        before = tuple(sorted((p, y, x, t) for p, (y, x, t) in mc.pieces.items()))
        self._history.append(
            _Commit(
                proposal.edge.id,
                kept,
                moved,
                before,
                self._bbox[kept],
                self._bbox[moved],
                len(self.e_unused),
            )
        )
        for p, y, x, t in before:
            ry, rx = turn_coords(y, x, proposal.turns)
            kc.add(p, ry + proposal.dy, rx + proposal.dx, (t + proposal.turns) % 4)
            self._cluster_of[p] = kept
        mb = self._moved_bbox(moved, proposal.turns, proposal.dy, proposal.dx)
        kb = self._bbox[kept]
        self._bbox[kept] = (
            min(mb[0], kb[0]),
            min(mb[1], kb[1]),
            max(mb[2], kb[2]),
            max(mb[3], kb[3]),
        )
        del self._bbox[moved]
        self._status[proposal.edge.id] = EdgeStatus.USED
        return kept

    def reject(self, proposal: MergeProposal) -> None:
        """Decline the proposed merge: nothing changes and the edge is deleted from E."""
        self._check(proposal)
        self._pending = None
        self._status[proposal.edge.id] = EdgeStatus.DELETED

    def place(self, proposal: MergeProposal, y: int, x: int, turns: int) -> int | str:
        """Decline the proposed merge and put its moved piece, a single piece, at cell
        ``(y, x)`` turned ``turns`` in the frame of :meth:`proposal_layout` instead (the
        supervisor's answer "not there: here"). The piece joins the other cluster through
        the edge to its best-fitting new neighbour there (a candidate edge, or one
        added for it). Returns the merged cluster's id, or why the placement cannot be
        made (nothing changes then)."""
        self._check(proposal)
        moved = proposal.moved
        if len(self._clusters[moved].pieces) != 1:
            return "only a merge of a single piece can be placed elsewhere"
        kept = proposal.cluster_b if moved == proposal.cluster_a else proposal.cluster_a
        kc = self._clusters[kept]
        (piece, (my, mx, mt)), = self._clusters[moved].pieces.items()
        # The proposal layout's frame is the kept cluster's, shifted to start at 0: the
        # shift is where the moved piece lands in the kept frame less its layout cell.
        ry, rx = turn_coords(my, mx, proposal.turns)
        lay = self.proposal_layout(proposal)
        ly, lx = (int(v) for v in lay[lay[:, 0] == piece][0, 1:3])
        ty, tx = y + ry + proposal.dy - ly, x + rx + proposal.dx - lx
        if (ty, tx) in kc.cells:
            return f"cell ({y}, {x}) holds piece {kc.cells[(ty, tx)]}"
        sides: list[tuple[int, int]] = []
        for d, (sy, sx) in enumerate(STEP):
            other = kc.cells.get((ty + sy, tx + sx))
            if other is not None:
                sides.append((4 * piece + (d - turns) % 4,
                              4 * other + (d + 2 - kc.pieces[other][2]) % 4))
        if not sides:
            return f"cell ({y}, {x}) has no neighbour in the cluster"
        kb = self._bbox[kept]
        if not self._fits_frame((min(kb[0], ty), min(kb[1], tx), max(kb[2], ty),
                                 max(kb[3], tx))):
            return f"cell ({y}, {x}) is outside the image's frame"
        e = np.array([s[0] for s in sides], dtype=np.int64)
        f = np.array([s[1] for s in sides], dtype=np.int64)
        best = int(np.argmin(self.compatibility.normalised(e, f)))
        edge = self.edge(self._edge_id(int(e[best]), int(f[best])))
        self._status[proposal.edge.id] = EdgeStatus.DELETED
        t = (turns - mt) % 4
        qy, qx = turn_coords(my, mx, t)
        self._serial += 1
        self._pending = MergeProposal(edge, proposal.cluster_a, proposal.cluster_b, moved,
                                      t, ty - qy, tx - qx, self._serial)
        return self.commit(self._pending)

    def _edge_id(self, side_e: int, side_f: int) -> int:
        """The id of the candidate edge between two edge sides, added if it is none."""
        lo, hi = min(side_e, side_f), max(side_e, side_f)
        hits = np.flatnonzero((np.asarray(self._side_a) == lo) & (np.asarray(self._side_b) == hi))
        if len(hits):
            return int(hits[0])
        pair_e, pair_f = np.array([lo], np.int64), np.array([hi], np.int64)
        self._side_a.append(lo)
        self._side_b.append(hi)
        self._score.append(float(self.compatibility.normalised(pair_e, pair_f)[0]))
        self._buddy.append(bool(self.compatibility.best_buddies(pair_e, pair_f)[0]))
        self._status.append(EdgeStatus.PENDING)
        self._seen = np.union1d(self._seen, [lo * (4 * self.n_pieces) + hi])
        return len(self._side_a) - 1

    def set_aside(self, proposal: MergeProposal) -> int:
        """Put the proposed merge's edge aside (neither used nor deleted) until
        :meth:`requeue` queues it again; returns the edge id."""
        self._check(proposal)
        self._pending = None
        self._status[proposal.edge.id] = EdgeStatus.UNUSED
        return proposal.edge.id

    def requeue(self, edge_ids: list[int]) -> None:
        """Queue edges put aside again (those still unused; see :meth:`set_aside`)."""
        self._requeue([e for e in edge_ids if self._status[e] == EdgeStatus.UNUSED])

    def undo(self) -> bool:
        """Split the last committed merge again and delete its edge. False if nothing to undo.

        Edges sent to ``e_unused`` since that commit are queued again: they were
        judged against the merged cluster.
        """
        if self._pending is not None:
            raise ProposalError("a merge is proposed: commit or reject it before undo")
        if not self._history:
            return False
        c = self._history.pop()
        kc = self._clusters[c.kept]
        mc = _Cluster()
        for p, y, x, t in c.moved_before:
            pos = kc.pieces.pop(p)
            del kc.cells[(pos[0], pos[1])]
            mc.add(p, y, x, t)
            self._cluster_of[p] = c.moved
        self._clusters[c.moved] = mc
        self._bbox[c.kept], self._bbox[c.moved] = c.bbox_kept, c.bbox_moved
        self._status[c.edge_id] = EdgeStatus.DELETED
        self._requeue(self.e_unused[c.unused_mark :])
        del self.e_unused[c.unused_mark :]
        return True

    def _requeue(self, edge_ids: list[int]) -> None:
        for edge_id in edge_ids:
            edge = self.edge(edge_id)
            self._status[edge_id] = EdgeStatus.PENDING
            tier = 0 if (edge.best_buddy or not self.best_buddies_first) else 1
            heapq.heappush(self._heap, (tier, edge.score, edge_id))

    def delete_pieces(self, pieces: list[int]) -> None:
        """SA intervention: take pieces out of their clusters as singleton forests.

        The edges in ``e_unused`` that touch them are queued again so that the
        pieces are reconnected through their edges. Clears the undo history.
        """
        if self._pending is not None:
            raise ProposalError("a merge is proposed: commit or reject it before deleting pieces")
        doomed = sorted(set(int(p) for p in pieces))
        for p in doomed:
            if not 0 <= p < self.n_pieces:
                raise ProposalError(f"no piece {p}")
        for p in doomed:
            cid = self._cluster_of[p]
            c = self._clusters[cid]
            if len(c.pieces) == 1:
                continue
            y, x, _ = c.pieces.pop(p)
            del c.cells[(y, x)]
            if cid == p:
                # The cluster is named after this piece: rename the rest after its smallest piece.
                new_id = min(c.pieces)
                self._clusters[new_id] = self._clusters.pop(cid)
                self._bbox.pop(cid)
                for q in c.pieces:
                    self._cluster_of[q] = new_id
                cid = new_id
            self._bbox[cid] = c.bbox()
            single = _Cluster()
            single.add(p, 0, 0, 0)
            self._clusters[p] = single
            self._bbox[p] = (0, 0, 0, 0)
            self._cluster_of[p] = p
        touched = set(doomed)
        # The supervisor judged these placements wrong: the edges that made them leave E.
        for edge_id, status in enumerate(self._status):
            if status == EdgeStatus.USED and self._touches(edge_id, touched):
                self._status[edge_id] = EdgeStatus.DELETED
        again = [e for e in self.e_unused if self._touches(e, touched)]
        requeued = set(again)
        self.e_unused[:] = [e for e in self.e_unused if e not in requeued]
        self._requeue(again)
        self._history.clear()

    # ------------------------------------------------------------------ autonomy
    def run(self, max_steps: int | None = None) -> int:
        """Autonomous mode: commit every proposal. Returns the number of merges."""
        merges = 0
        while not self.is_complete() and (max_steps is None or merges < max_steps):
            proposal = self.propose()
            if proposal is None:
                break
            self.commit(proposal)
            merges += 1
        return merges

    def piece_turns(self, piece: int) -> int:
        """Current quarter turns of a piece in its cluster (for the SC metric: use with
        ``numpy.rot90(pieces[piece], turns)``)."""
        return self.placement(piece)[3]
