"""Answers that say where a piece goes: a wrong merge of a single piece answered with
its cell (`edit` `{y, x, turns}`): the TBR's `place`, the simulated supervisor's
`place_single`, and the agent's checks of such an answer."""

from __future__ import annotations

import numpy as np
import pytest

from agents.puzzle.jisa_agent import PuzzleAgent
from agents.puzzle.pieces import make_puzzle
from agents.puzzle.tbr import STEP, EdgeStatus, MergeProposal, TreeReconstruction
from agents.supervisor.puzzle_judge import Truth
from agents.supervisor.sim import SimSupervisor
from bus_schema import Envelope
from bus_schema.events import Error, HelpRequest, HelpResponse, TimerSet, offer_of
from bus_schema.puzzle import PuzzleTask, PuzzleTruth

from .helpers import AgentFeed
from .test_declines import _tiny
from .test_judge import _image, _true_layout


def _single_proposal(tbr: TreeReconstruction, at_least: int = 2) -> MergeProposal:
    """Commit proposals until one moves a single piece into a cluster of `at_least`."""
    while (p := tbr.propose()) is not None:
        kept = p.cluster_b if p.moved == p.cluster_a else p.cluster_a
        if tbr.cluster_size(p.moved) == 1 and tbr.cluster_size(kept) >= at_least:
            return p
        tbr.commit(p)
    raise AssertionError("no merge of a single piece")


def _free_neighbour_cell(tbr: TreeReconstruction, p: MergeProposal) -> tuple[int, int]:
    """A free cell next to the kept cluster, other than the proposed one (layout frame)."""
    lay = tbr.proposal_layout(p)
    moved_piece = next(iter(set(lay[:, 0].tolist()) - set(
        tbr.layout(p.cluster_b if p.moved == p.cluster_a else p.cluster_a)[:, 0].tolist())))
    cells = {(int(y), int(x)) for q, y, x, _ in lay.tolist() if q != moved_piece}
    proposed = tuple(int(v) for v in lay[lay[:, 0] == moved_piece][0, 1:3])
    for y, x in sorted(cells):
        for dy, dx in STEP:
            c = (y + dy, x + dx)
            if c not in cells and c != proposed:
                return c
    raise AssertionError("no free cell")


def test_place_puts_the_single_piece_at_the_cell_and_deletes_the_proposed_edge() -> None:
    tbr, _ = _tiny()
    tbr.frame_active = False  # any free cell next to the cluster may be chosen
    p = _single_proposal(tbr)
    y, x = _free_neighbour_cell(tbr, p)
    before = tbr.proposal_layout(p)
    piece = next(q for q in before[:, 0].tolist() if tbr.cluster_of(q) == p.moved)
    anchor = next(q for q in before[:, 0].tolist() if q != piece)
    ay, ax = (int(v) for v in before[before[:, 0] == anchor][0, 1:3])
    kept = tbr.place(p, y, x, 3)
    assert isinstance(kept, int) and tbr.pending is None
    assert tbr.status(p.edge.id) == EdgeStatus.DELETED
    _, py, px, pt = tbr.placement(piece)
    _, qy, qx, _ = tbr.placement(anchor)
    assert tbr.cluster_of(piece) == tbr.cluster_of(anchor) == kept
    assert (py - qy, px - qx, pt) == (y - ay, x - ax, 3)  # where it was told, as turned
    used = [e for e in tbr.edges if tbr.status(e.id) == EdgeStatus.USED
            and piece in (e.piece_a, e.piece_b)]
    assert len(used) == 1  # the edge that joined it, to one of its new neighbours


def test_a_placement_the_cluster_cannot_take_changes_nothing() -> None:
    tbr, _ = _tiny()
    tbr.frame_active = False
    p = _single_proposal(tbr)
    lay = tbr.proposal_layout(p)
    digest = tbr.digest()
    taken = tuple(int(v) for v in lay[0, 1:3])
    assert "holds piece" in str(tbr.place(p, *taken, 0))
    assert "no neighbour" in str(tbr.place(p, 50, 50, 0))
    assert tbr.digest() == digest and tbr.pending == p  # still proposed
    tbr.reject(p)


def test_only_a_single_piece_can_be_placed() -> None:
    tbr, _ = _tiny()
    while (p := tbr.propose()) is not None and tbr.cluster_size(p.moved) == 1:
        tbr.commit(p)
    assert p is not None, "the tiny puzzle should merge two clusters at some point"
    assert tbr.place(p, 0, 0, 0) == "only a merge of a single piece can be placed elsewhere"


def _truth() -> tuple[Truth, np.ndarray]:
    pz = make_puzzle(_image(), 4, seed=1)
    pieces = np.clip(pz.pieces, 0, 255).astype(np.uint8)
    return Truth.with_pieces(pz.rows, pz.cols, pz.origin, pz.turns, pieces), pieces


@pytest.mark.parametrize("q", [0, 1, 2, 3])
def test_the_judge_names_the_true_cell_of_a_misplaced_single_piece(q: int) -> None:
    truth, _ = _truth()
    layout = _true_layout(truth, q, shift=(3, 3))
    moved = 7
    right = layout[layout[:, 0] == moved][0].copy()
    wrong = layout.copy()
    # Take the piece out of its cell and put it, turned, beside the assembly's corner.
    lo = wrong[wrong[:, 0] != moved][:, 1:3].min(axis=0)
    wrong[wrong[:, 0] == moved, 1:4] = [lo[0] - 1, lo[1], (right[3] + 1) % 4]
    part = (wrong[:, 0] == moved).astype(np.int8)
    assert not truth.merge_correct(wrong, part)
    cell = truth.place_single(wrong, part)
    assert cell is not None
    fixed = wrong.copy()
    fixed[fixed[:, 0] == moved, 1:4] = [cell["y"], cell["x"], cell["turns"]]
    assert truth.merge_correct(fixed, part) and truth.misplaced(fixed) == []
    # Its cell taken by another piece: nothing to place it in, only a decline.
    blocker = wrong.copy()
    other = int(blocker[(blocker[:, 0] != moved)][0, 0])
    blocker[blocker[:, 0] == other, 1:3] = [cell["y"], cell["x"]]
    assert truth.place_single(blocker, part) is None
    # Two clusters of several pieces: not a placement.
    both = (wrong[:, 0] % 2).astype(np.int8)
    assert truth.place_single(wrong, both) is None


def test_the_simulated_supervisor_places_only_when_told_to() -> None:
    truth, pieces = _truth()
    layout = _true_layout(truth, 0, shift=(3, 3))
    moved = 7
    lo = layout[layout[:, 0] != moved][:, 1:3].min(axis=0)
    layout[layout[:, 0] == moved, 1:3] = [lo[0] - 1, lo[1]]
    part = (layout[:, 0] == moved).astype(np.int8)
    req = HelpRequest("puzzle1-3", "puzzle1", "merge_approval", "p_error", 0.9, 0.7,
                      "timeout_default", 10**10, True, "approve",
                      payload={"pieces": [moved, int(layout[0, 0])]},
                      arrays={"layout": layout.astype(np.int32), "part": part})
    for place, decision in ((False, "decline"), (True, "edit")):
        sup = SimSupervisor()
        state = sup.init("supervisor", {"no_response_p": 0.0, "error_p": 0.0,
                                        "place": place}, 0)
        for body in (PuzzleTask("puzzle1", "x", truth.rows, truth.cols, pieces),
                     PuzzleTruth("puzzle1", truth.rows, truth.cols, truth.origin, truth.turns)):
            state, _ = sup.step(state, Envelope("s", "launcher", 1, 0, body))
        state, _ = sup.step(state, Envelope("s", "puzzle1", 1, 5, req))
        state, out = sup.step(state, Envelope("s", "coordinator", 2, 10, offer_of(req)))
        [timer] = [o for o in out if isinstance(o, TimerSet)]
        assert state.planned["puzzle1-3"].response.decision == decision
        if place:
            assert state.planned["puzzle1-3"].response.edit == truth.place_single(layout, part)
            assert timer.due_ns >= 10 + state.latency_min_ns + state.place_extra_ns


def _awaiting(f: AgentFeed, single: bool) -> HelpRequest:
    out = f.task()
    for _ in range(500):
        [r] = [o for o in out if isinstance(o, HelpRequest)]
        assert f.state.tbr is not None and f.state.proposal is not None
        if (f.state.tbr.cluster_size(f.state.proposal.moved) == 1) == single:
            return r
        out = f.send(HelpResponse(r.request_id, "approve", "supervisor"))
    raise AssertionError("no such request")


@pytest.mark.parametrize("edit, why", [
    ({"y": 0, "x": 0}, "a placement is {y, x, turns}"),
    ({"y": 0, "x": 0, "turns": 4}, "a placement is {y, x, turns}"),
    ({"y": 0.5, "x": 0, "turns": 0}, "a placement is {y, x, turns}"),
])
def test_a_malformed_placement_is_refused_and_the_merge_still_waits(edit: dict, why: str
                                                                   ) -> None:
    f = AgentFeed("jisa")
    r = _awaiting(f, single=True)
    digest = PuzzleAgent().digest(f.state)
    [err] = f.send(HelpResponse(r.request_id, "edit", "supervisor", edit=edit))
    assert isinstance(err, Error) and why in err.reason
    assert PuzzleAgent().digest(f.state) == digest and f.state.pending == r.request_id


def test_a_merge_of_two_clusters_placed_is_taken_as_a_decline_and_said() -> None:
    f = AgentFeed("jisa")
    r = _awaiting(f, single=False)
    assert f.state.proposal is not None
    edge = f.state.proposal.edge.id
    out = f.send(HelpResponse(r.request_id, "edit", "supervisor",
                              edit={"y": 0, "x": 0, "turns": 0}))
    [err] = [o for o in out if isinstance(o, Error)]
    assert "only a merge of a single piece can be placed elsewhere" in err.reason
    assert f.state.tbr is not None and f.state.tbr.status(edge) == EdgeStatus.DELETED
    assert f.state.pending != r.request_id  # on to the next proposal: nothing waits


def test_the_coordinator_refuses_an_edit_of_a_merge_that_names_no_cell() -> None:
    from bus_schema.puzzle import is_placement

    assert is_placement({"y": -1, "x": 3, "turns": 2})
    for bad in ({}, {"y": 0, "x": 0}, {"y": 0, "x": 0, "turns": 4}, {"y": True, "x": 0,
                "turns": 0}, {"y": 0.0, "x": 0, "turns": 0}, {"x": 0, "y": 0, "theta": 1},
                [0, 0, 0]):
        assert not is_placement(bad), bad


def test_an_unplaceable_cell_is_taken_as_a_decline_and_said() -> None:
    f = AgentFeed("jisa")
    r = _awaiting(f, single=True)
    assert f.state.tbr is not None and f.state.proposal is not None
    edge = f.state.proposal.edge.id
    out = f.send(HelpResponse(r.request_id, "edit", "supervisor",
                              edit={"y": 99, "x": 99, "turns": 0}))
    [err] = [o for o in out if isinstance(o, Error)]
    assert err.reason.startswith("placement not made, taken as a decline: cell (99, 99)")
    assert f.state.tbr.status(edge) == EdgeStatus.DELETED
    assert f.state.counts["placed"] == 0 and f.state.pending != r.request_id


def test_a_placement_is_applied_and_counted() -> None:
    f = AgentFeed("jisa")
    r = _awaiting(f, single=True)
    tbr, p = f.state.tbr, f.state.proposal
    assert tbr is not None and p is not None
    y, x = _free_neighbour_cell(tbr, p)
    piece = next(q for q in tbr.proposal_layout(p)[:, 0].tolist() if tbr.cluster_of(q) == p.moved)
    merges = f.state.merges
    out = f.send(HelpResponse(r.request_id, "edit", "supervisor",
                              edit={"y": y, "x": x, "turns": 2}))
    assert not [o for o in out if isinstance(o, Error)]
    assert f.state.counts["placed"] == 1 and f.state.merges == merges + 1
    assert tbr.placement(piece)[3] == 2 and tbr.cluster_size(tbr.cluster_of(piece)) > 1


def test_the_coordinator_keeps_the_merge_open_after_an_edit_without_a_cell() -> None:
    from .test_coordinator import Feed, req

    f = Feed()
    f("p1", req("p1-1", "p1"), 0)
    [err] = f("supervisor", HelpResponse("p1-1", "edit", "supervisor", edit={"y": 1}), 1)
    assert isinstance(err, Error) and "edit is the single piece's cell" in err.reason
    out = f("supervisor", HelpResponse("p1-1", "edit", "supervisor",
                                       edit={"y": 1, "x": -1, "turns": 3}), 2)
    assert [o.edit for o in out if isinstance(o, HelpResponse)] == [
        {"y": 1, "x": -1, "turns": 3}]  # routed to the agent


def test_only_a_single_piece_beside_a_cluster_is_a_side_to_place() -> None:
    from bus_schema.puzzle import single_side

    assert single_side(np.array([0, 0, 1], np.int8)) == 1
    assert single_side(np.array([0, 1, 1, 1], np.int8)) == 0
    for no in ([0, 1], [0, 0, 1, 1], [0, 0, 0], []):
        assert single_side(np.array(no, np.int8)) is None, no
