"""The puzzle agent's JISA behaviour, fed plain events."""

from __future__ import annotations

from agents.puzzle.tbr import EdgeStatus
from bus_schema.events import Error, HelpRequest, HelpResponse, HelpTimeout, Intervention
from bus_schema.interventions import DeletePieces
from bus_schema.puzzle import PuzzleClusters, PuzzleSolved

from .helpers import AgentFeed


def _request(out: list) -> HelpRequest:  # type: ignore[type-arg]
    [r] = [o for o in out if isinstance(o, HelpRequest)]
    return r


def _drive_to_solved(f: AgentFeed, out: list, decision: str = "approve") -> PuzzleSolved:  # type: ignore[type-arg]
    for _ in range(2000):
        solved = [o for o in out if isinstance(o, PuzzleSolved)]
        if solved:
            return solved[0]
        r = _request(out)
        out = f.send(HelpResponse(r.request_id, decision if r.task == "merge_approval"
                                  else "approve", "supervisor"))
    raise AssertionError("never solved")


def test_low_entropy_merge_asks_with_the_temporary_cluster() -> None:
    f = AgentFeed()
    out = f.task()
    r = _request(out)
    assert r.task == "merge_approval" and r.sc_metric == "glcm_entropy"
    assert r.sc_value < r.sc_threshold and r.blocking
    assert r.no_response_strategy == "timeout_default" and r.default_decision == "approve"
    a, b = r.payload["pieces"]
    assert set(r.payload["location"]) == {str(a), str(b)}
    layout = r.arrays["layout"]
    assert {a, b} <= set(layout[:, 0].tolist())
    assert r.arrays["image"].dtype.name == "uint8" and r.arrays["image"].ndim == 3
    assert any(isinstance(o, PuzzleClusters) for o in out)
    assert f.state.phase == "awaiting_merge"


def test_decline_deletes_the_edge_and_approve_commits() -> None:
    f = AgentFeed()
    r = _request(f.task())
    edge = f.state.proposal.edge  # type: ignore[union-attr]
    merges = f.state.merges
    out = f.send(HelpResponse(r.request_id, "decline", "supervisor"))
    assert f.state.tbr.status(edge.id) == EdgeStatus.DELETED  # type: ignore[union-attr]
    assert f.state.merges >= merges
    r2 = _request(out)
    edge2 = f.state.proposal.edge  # type: ignore[union-attr]
    assert edge2.id != edge.id
    merges = f.state.merges
    f.send(HelpResponse(r2.request_id, "approve", "supervisor"))
    assert f.state.tbr.status(edge2.id) == EdgeStatus.USED  # type: ignore[union-attr]
    assert f.state.merges > merges


def test_a_timeout_proceeds_with_the_merge() -> None:
    f = AgentFeed()
    r = _request(f.task())
    edge = f.state.proposal.edge  # type: ignore[union-attr]
    f.send(HelpTimeout(r.request_id, "timeout_default", "approve"))
    assert f.state.tbr.status(edge.id) == EdgeStatus.USED  # type: ignore[union-attr]
    assert f.state.counts["timeouts"] == 1


def test_deletion_reforms_singletons_and_the_puzzle_still_completes() -> None:
    f = AgentFeed()
    out = f.task()
    for _ in range(6):  # grow a cluster
        out = f.send(HelpResponse(_request(out).request_id, "approve", "supervisor"))
    tbr = f.state.tbr
    assert tbr is not None
    cid = tbr.cluster_ids()[0]
    victims = tuple(int(p) for p in tbr.layout(cid)[:3, 0])
    # Arrives while a merge awaits its answer: applied right after the answer.
    assert f.send(Intervention("iv1", "puzzle1", DeletePieces(cid, victims))) == []
    assert f.state.deferred
    r = _request(out)
    merges_before = tbr.count(EdgeStatus.USED)
    out = f.send(HelpResponse(r.request_id, "approve", "supervisor"))
    assert f.state.counts["deleted_pieces"] == 3 and not f.state.deferred
    assert tbr.count(EdgeStatus.USED) <= merges_before + 1  # edges of the victims undone
    solved = _drive_to_solved(f, out)
    assert (solved.grid >= 0).all()


def test_bad_inputs_are_rejected_with_state_unchanged() -> None:
    f = AgentFeed()
    r = _request(f.task())
    digest = f.agent.digest(f.state)
    [e1] = f.send(HelpResponse("puzzle1-999", "approve", "supervisor"))
    [e2] = f.send(HelpResponse(r.request_id, "edit", "supervisor"))
    assert all(isinstance(e, Error) and e.stage == "reducer" for e in (e1, e2))
    assert "no open request" in e1.reason and "a placement is {y, x, turns}" in e2.reason
    assert f.agent.digest(f.state) == digest
    assert f.send(HelpResponse("puzzle2-1", "approve", "supervisor")) == []  # not ours
    tbr = f.state.tbr
    assert tbr is not None
    cid = tbr.cluster_ids()[0]
    stranger = next(p for p in range(48) if tbr.cluster_of(p) != cid)
    # While a merge is pending a deletion is deferred; it is judged when applied.
    assert f.send(Intervention("iv", "puzzle1", DeletePieces(cid, (stranger,)))) == []
    out = f.send(HelpResponse(r.request_id, "approve", "supervisor"))
    err = next(o for o in out if isinstance(o, Error))
    assert "not in cluster" in err.reason
    assert f.send(Intervention("iv2", "puzzle1", DeletePieces(99999, (1,)))) == []
    out = f.send(HelpResponse(_request(out).request_id, "approve", "supervisor"))
    assert "no cluster 99999" in next(o for o in out if isinstance(o, Error)).reason


def test_trim_frame_edit_out_of_bounds_is_rejected_and_asked_again() -> None:
    f = AgentFeed()
    out = f.task()
    for _ in range(500):
        r = _request(out)
        if r.task == "trim_approval":
            break
        out = f.send(HelpResponse(r.request_id, "approve", "supervisor"))
    assert r.task == "trim_approval" and f.state.phase == "awaiting_trim"
    out = f.send(HelpResponse(r.request_id, "edit", "supervisor", edit={"y": 500, "x": 0,
                                                                         "turns": 0}))
    err = next(o for o in out if isinstance(o, Error))
    assert "does not overlap" in err.reason
    again = _request(out)
    assert again.task == "trim_approval" and again.request_id != r.request_id
    frame = again.payload["frame"]
    out = f.send(HelpResponse(again.request_id, "edit", "supervisor",
                              edit={"y": frame["y"], "x": frame["x"], "turns": frame["turns"]}))
    solved = next(o for o in out if isinstance(o, PuzzleSolved))
    assert solved.frame[:2] == (frame["y"], frame["x"])


def test_the_request_says_which_part_each_piece_comes_from() -> None:
    f = AgentFeed()
    r = _request(f.task())
    p = f.state.proposal
    tbr = f.state.tbr
    assert p is not None and tbr is not None
    layout, part = r.arrays["layout"], r.arrays["part"]
    assert len(part) == len(layout) and set(part.tolist()) == {0, 1}
    in_b = set(tbr.layout(p.cluster_b)[:, 0].tolist())
    assert {int(q) for q, s in zip(layout[:, 0], part, strict=True) if s == 1} == in_b


def test_a_sure_match_does_not_ask_whatever_its_entropy() -> None:
    asks_all = AgentFeed()
    first = _request(asks_all.task())
    assert first.task == "merge_approval"
    sure = AgentFeed(sure_score=1e9)  # every match counts as sure: nothing to ask
    out = sure.task()
    assert all(r.task == "trim_approval" for r in out if isinstance(r, HelpRequest))
    assert sure.state.counts["merge_requests"] == 0 and sure.state.merges > 0
    # Below the default cut-off only: a merge at the cut-off or above asks.
    f = AgentFeed(sure_score=0.1)
    r = _request(f.task())
    assert r.task == "merge_approval"
    assert f.state.proposal is not None and f.state.proposal.edge.score >= 0.1


def _to_trim(f: AgentFeed) -> HelpRequest:
    out = f.task()
    for _ in range(500):
        r = _request(out)
        if r.task == "trim_approval":
            return r
        out = f.send(HelpResponse(r.request_id, "approve", "supervisor"))
    raise AssertionError("never asked for the trim frame")


def test_a_deletion_while_the_trim_frame_awaits_is_applied_then_the_frame_asked_again() -> None:
    f = AgentFeed(sure_score=1e9)  # no merge requests: straight to the trim frame
    r = _to_trim(f)
    tbr = f.state.tbr
    assert tbr is not None and f.state.phase == "awaiting_trim"
    cid = int(r.payload["cluster"])
    victims = tuple(int(p) for p in tbr.layout(cid)[:2, 0])
    assert f.send(Intervention("iv1", "puzzle1", DeletePieces(cid, victims))) == []
    assert f.state.deferred and f.state.phase == "awaiting_trim"
    out = f.send(HelpResponse(r.request_id, "approve", "supervisor"))
    assert f.state.counts["deleted_pieces"] == 2 and not f.state.deferred
    assert not any(isinstance(o, PuzzleSolved) for o in out)
    again = _request(out)  # the pieces reconnected; the new assembly's frame is asked
    assert again.task == "trim_approval" and again.request_id != r.request_id
    assert tbr.is_complete()
    out = f.send(HelpResponse(again.request_id, "approve", "supervisor"))
    assert (next(o for o in out if isinstance(o, PuzzleSolved)).grid >= 0).all()


def test_an_arrangement_declined_often_enough_is_not_proposed_again() -> None:
    import dataclasses

    f = AgentFeed(learn_after=2)
    r = _request(f.task())
    p = f.state.proposal
    tbr = f.state.tbr
    assert p is not None and tbr is not None and f.state.looks is not None
    assert tbr.cluster_size(p.moved) == 1  # at the start every cluster is one piece
    agent, state = f.agent, f.state
    assert not agent._was_declined(state, p)
    agent._remember_decline(state, p)
    assert not agent._was_declined(state, p)  # once may be a mistake
    agent._remember_decline(state, p)
    assert agent._was_declined(state, p)
    # A look-alike singleton in the same place is the same picture; another look is not.
    moved = p.moved
    other = next(q for q in range(len(state.looks)) if tbr.cluster_size(q) == 1
                 and q not in (p.cluster_a, p.cluster_b))
    twin = dataclasses.replace(p, moved=other, cluster_a=p.cluster_a if p.moved == p.cluster_b
                               else other, cluster_b=p.cluster_b if p.moved == p.cluster_a
                               else other)
    assert not agent._was_declined(state, twin)
    state.looks[other] = state.looks[moved]
    assert agent._was_declined(state, twin)
    # Deleting a piece forgets what was declined next to it.
    anchors = {a for a, _ in agent._seam_keys(state, p)}
    agent._forget(state, anchors)
    assert not agent._was_declined(state, p) and not any(state.declined.values())
    # The first request is still open and answered as usual.
    f.send(HelpResponse(r.request_id, "decline", "supervisor"))
    assert f.state.counts["declines"] == 1


def test_without_learning_nothing_is_remembered() -> None:
    f = AgentFeed(learn_after=0)
    r = _request(f.task())
    f.send(HelpResponse(r.request_id, "decline", "supervisor"))
    assert f.state.declined == {} and f.state.counts["learned_declines"] == 0
