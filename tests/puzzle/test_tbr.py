from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from agents.puzzle.compatibility import Compatibility
from agents.puzzle.errors import ProposalError
from agents.puzzle.pieces import Puzzle, make_puzzle
from agents.puzzle.tbr import EdgeStatus, TreeReconstruction, turn_coords


@pytest.fixture(scope="module")
def puzzle(photo: NDArray[np.uint8]) -> Puzzle:
    return make_puzzle(photo, 28, seed=5)


@pytest.fixture(scope="module")
def compat(puzzle: Puzzle) -> Compatibility:
    return Compatibility.from_pieces(puzzle.pieces)


def layouts(tbr: TreeReconstruction) -> list[list[list[int]]]:
    return [lay.tolist() for lay in tbr.layouts()]


def test_turn_coords_is_a_counter_clockwise_quarter_turn() -> None:
    # What was right of the origin is above it after a counter-clockwise turn.
    assert turn_coords(0, 1, 1) == (-1, 0)
    assert turn_coords(2, 3, 4) == (2, 3)


def test_propose_then_reject_deletes_the_edge_and_changes_no_cluster(compat: Compatibility) -> None:
    tbr = TreeReconstruction(compat, frame=(6, 8))
    before = layouts(tbr)
    first = tbr.propose()
    assert first is not None
    temp = tbr.proposal_layout(first)
    assert sorted(temp[:, 0].tolist()) == sorted(first.pieces)
    assert abs(temp[0, 1] - temp[1, 1]) + abs(temp[0, 2] - temp[1, 2]) == 1  # side by side
    with pytest.raises(ProposalError):
        tbr.propose()
    tbr.reject(first)
    assert tbr.status(first.edge.id) == EdgeStatus.DELETED
    assert layouts(tbr) == before
    second = tbr.propose()
    assert second is not None and second.edge.id != first.edge.id
    with pytest.raises(ProposalError):
        tbr.commit(first)  # stale


def test_commit_applies_the_proposed_layout_and_undo_restores(compat: Compatibility) -> None:
    tbr = TreeReconstruction(compat, frame=(6, 8))
    for _ in range(10):
        p = tbr.propose()
        assert p is not None
        tbr.commit(p)
    before, n_clusters = layouts(tbr), len(tbr.cluster_ids())
    proposal = tbr.propose()
    assert proposal is not None
    expected = tbr.proposal_layout(proposal).tolist()
    merged = tbr.commit(proposal)
    assert tbr.layout(merged).tolist() == expected
    assert len(tbr.cluster_ids()) == n_clusters - 1
    assert tbr.status(proposal.edge.id) == EdgeStatus.USED
    assert tbr.undo()
    assert layouts(tbr) == before
    assert tbr.status(proposal.edge.id) == EdgeStatus.DELETED
    # The undone edge is never proposed again.
    while (p := tbr.propose()) is not None:
        assert p.edge.id != proposal.edge.id
        tbr.commit(p)


def test_edges_inside_one_cluster_go_to_e_unused(compat: Compatibility) -> None:
    tbr = TreeReconstruction(compat, frame=(6, 8))
    tbr.run()
    assert tbr.is_complete()
    assert tbr.e_unused
    for edge_id in tbr.e_unused:
        assert tbr.status(edge_id) == EdgeStatus.UNUSED
    used = [e for e in tbr.edges if tbr.status(e.id) == EdgeStatus.USED]
    assert len(used) == compat.n_pieces - 1  # a spanning tree


def test_deleted_pieces_become_singletons_and_reconnect(compat: Compatibility) -> None:
    tbr = TreeReconstruction(compat, frame=(6, 8))
    tbr.run()
    solved = tbr.layouts()[0]
    doomed = [3, 17, 30]
    tbr.delete_pieces(doomed)
    ids = tbr.cluster_ids()
    assert len(ids) == 4
    assert len(tbr.layout(ids[0])) == compat.n_pieces - 3
    for piece in doomed:
        assert tbr.cluster_of(piece) == piece
        assert tbr.layout(piece).tolist() == [[piece, 0, 0, 0]]
    assert not tbr.undo()  # deleting clears the undo history
    tbr.run()
    assert tbr.is_complete()
    # Reconnected through their edges, the pieces are back where they belong.
    np.testing.assert_array_equal(tbr.layouts()[0], solved)


def test_deleting_the_piece_that_names_a_cluster_renames_it(compat: Compatibility) -> None:
    tbr = TreeReconstruction(compat, frame=(6, 8))
    tbr.run()
    (cid,) = tbr.cluster_ids()
    tbr.delete_pieces([cid])
    rest = [c for c in tbr.cluster_ids() if c != cid]
    assert len(rest) == 1 and rest[0] in tbr.layout(rest[0])[:, 0].tolist()
    assert all(tbr.cluster_of(int(p)) == rest[0] for p in tbr.layout(rest[0])[:, 0])


def test_the_state_is_deterministic(puzzle: Puzzle) -> None:
    def trace() -> list[str]:
        tbr = TreeReconstruction(Compatibility.from_pieces(puzzle.pieces), frame=(6, 8))
        digests = [tbr.digest()]
        while (p := tbr.propose()) is not None:
            if p.edge.id % 5 == 0:
                tbr.reject(p)
            else:
                tbr.commit(p)
            digests.append(tbr.digest())
        return digests

    first = trace()
    assert first == trace()
    assert len(set(first)) == len(first)  # every step changes the state


def test_a_merge_that_would_leave_the_frame_is_refused(compat: Compatibility) -> None:
    # A 2x3 frame: no cluster may outgrow 2x3 (or 3x2) cells.
    tbr = TreeReconstruction(compat, frame=(2, 3), relax_frame=False)
    tbr.run()
    for lay in tbr.layouts():
        h, w = lay[:, 1].max() + 1, lay[:, 2].max() + 1
        assert (h <= 2 and w <= 3) or (h <= 3 and w <= 2)
    assert not tbr.is_complete()


def test_the_frame_is_relaxed_when_no_merge_fits(compat: Compatibility) -> None:
    tbr = TreeReconstruction(compat, frame=(2, 3))
    tbr.run()
    assert tbr.is_complete() and not tbr.frame_active


def test_deleting_a_piece_deletes_the_edges_that_placed_it(compat: Compatibility) -> None:
    tbr = TreeReconstruction(compat, frame=(6, 8))
    tbr.run()
    placed_by = [
        e.id
        for e in tbr.edges
        if tbr.status(e.id) == EdgeStatus.USED and 11 in (e.piece_a, e.piece_b)
    ]
    assert placed_by
    tbr.delete_pieces([11])
    assert all(tbr.status(i) == EdgeStatus.DELETED for i in placed_by)


def test_merge_support_defers_but_still_completes(compat: Compatibility) -> None:
    tbr = TreeReconstruction(compat, frame=(6, 8), merge_support=True)
    tbr.run()
    assert tbr.is_complete()
    with pytest.raises(ProposalError):
        tbr.delete_pieces([compat.n_pieces])


def test_seam_lists_every_pair_the_merge_makes_adjacent_in_the_anchor_frame(
        compat: Compatibility) -> None:
    tbr = TreeReconstruction(compat, frame=(6, 8))
    checked = 0
    while (p := tbr.propose()) is not None and checked < 40:
        kept = p.cluster_b if p.moved == p.cluster_a else p.cluster_a
        moved = set(tbr.layout(p.moved)[:, 0].tolist())
        rows = {int(r[0]): r[1:] for r in tbr.proposal_layout(p)}
        expected = set()
        for a in tbr.layout(kept)[:, 0].tolist():
            for b in moved:
                (ya, xa, ta), (yb, xb, tb) = rows[a], rows[b]
                if abs(ya - yb) + abs(xa - xb) == 1:
                    dy, dx = turn_coords(int(yb - ya), int(xb - xa), -int(ta) % 4)
                    expected.add((a, b, dy, dx, int(tb - ta) % 4))
        seam = tbr.seam(p)
        assert set(seam) == expected and len(seam) == len(expected) >= 1
        assert all(abs(dy) + abs(dx) == 1 for _, _, dy, dx, _ in seam)
        assert tbr.cluster_size(kept) + tbr.cluster_size(p.moved) == len(rows)
        tbr.commit(p)
        checked += 1
    assert checked == 40
