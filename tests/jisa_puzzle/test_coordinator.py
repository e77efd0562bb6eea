"""The coordinator's SC and SA handlers fed plain event lists (no bus)."""

from __future__ import annotations

from typing import Any

import numpy as np

from bus_schema import Envelope, Event
from bus_schema.events import (
    AgentHello,
    Error,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
    TimerCancel,
    TimerFired,
    TimerSet,
)
from bus_schema.interventions import CorrectPose, DeletePieces, SetCells
from coordinator.jisac import Coordinator, CoordinatorState


class Feed:
    def __init__(self, **config: Any) -> None:
        self.c = Coordinator()
        self.state: CoordinatorState = self.c.init("coordinator", config, 0)
        self.seq: dict[str, int] = {}

    def __call__(self, source: str, body: Event, t: int = 0) -> list[Event]:
        seq = self.seq.get(source, 0)
        self.seq[source] = seq + 1
        self.state, out = self.c.step(self.state, Envelope("s", source, seq, t, body))
        return list(out)


def req(rid: str, who: str, blocking: bool = True, strategy: str = "timeout_default",
        timeout_s: float = 10, task: str = "merge_approval") -> HelpRequest:
    return HelpRequest(rid, who, task, "glcm_entropy", 1.0, 2.0, strategy,  # type: ignore[arg-type]
                       int(timeout_s * 1e9), blocking, "approve")


def hello(f: Feed, agent: str, kind: str) -> None:
    f(agent, AgentHello(agent, kind, {}, 0, "v"))


def test_blocking_requests_are_offered_first_one_at_a_time() -> None:
    f = Feed()
    out = f("p1", req("p1-1", "p1", blocking=False, strategy="hold_and_continue"), 1)
    assert [type(o) for o in out] == [HelpRequest]  # offered at once: nothing else waits
    assert f("p2", req("p2-1", "p2", blocking=False, strategy="wait"), 2) == []
    out = f("p3", req("p3-1", "p3", blocking=True), 3)
    assert [type(o) for o in out] == [TimerSet]  # queued behind the offered one
    out = f("supervisor", HelpResponse("p1-1", "approve", "supervisor"), 4)
    forwarded = [o for o in out if isinstance(o, HelpResponse)]
    offered = [o for o in out if isinstance(o, HelpRequest)]
    assert forwarded[0].request_id == "p1-1"
    assert [o.request_id for o in offered] == ["p3-1"]  # blocking before the older one
    assert f.state.table.queue_order() == ["p3-1", "p2-1"]


def test_requests_are_offered_by_reference() -> None:
    """The offer keeps what orders the offers and runs the time-outs, not the payload or
    the arrays: those the supervisor takes from the agent's own request."""
    f = Feed()
    big = HelpRequest(**{**req("p1-1", "p1", strategy="rerequest", timeout_s=2).__dict__,
                         "payload": {"pieces": [3, 4]},
                         "arrays": {"image": np.zeros((64, 64, 3), np.uint8)}})
    timer, offer = f("p1", big, 0)
    assert isinstance(timer, TimerSet) and isinstance(offer, HelpRequest)
    assert offer == HelpRequest(**{**big.__dict__, "payload": {}, "arrays": {}})
    again = f("coordinator", TimerFired(timer.timer_id, timer.due_ns), timer.due_ns)
    assert [o for o in again if isinstance(o, HelpRequest)] == [offer]  # re-offered alike


def test_timeout_default_decides_and_offers_the_next() -> None:
    f = Feed()
    [timer, _offer] = f("p1", req("p1-1", "p1", timeout_s=5), 0)
    assert isinstance(timer, TimerSet) and timer.due_ns == 5_000_000_000
    f("p2", req("p2-1", "p2"), 1)
    out = f("coordinator", TimerFired(timer.timer_id, timer.due_ns), timer.due_ns)
    assert isinstance(out[0], HelpTimeout) and out[0].outcome == "approve"
    assert [o.request_id for o in out if isinstance(o, HelpRequest)] == ["p2-1"]
    late = f("supervisor", HelpResponse("p1-1", "decline", "supervisor"), 6)
    assert isinstance(late[0], Error) and "already timed out" in late[0].reason


def test_rerequest_offers_again_and_keeps_waiting() -> None:
    f = Feed()
    timer = f("p1", req("p1-1", "p1", strategy="rerequest", timeout_s=2), 0)[0]
    assert isinstance(timer, TimerSet)
    out = f("coordinator", TimerFired(timer.timer_id, timer.due_ns), timer.due_ns)
    kinds = [type(o) for o in out]
    assert kinds == [HelpTimeout, HelpRequest, TimerSet]
    assert out[0].outcome == "rerequest"  # type: ignore[union-attr]
    out = f("supervisor", HelpResponse("p1-1", "approve", "supervisor"), 3 * 10**9)
    assert [type(o) for o in out] == [TimerCancel, HelpResponse]


def test_wait_strategy_sets_no_timer() -> None:
    f = Feed()
    out = f("p1", req("p1-1", "p1", strategy="wait"), 0)
    assert [type(o) for o in out] == [HelpRequest]


def test_bad_responses_are_rejected_and_change_nothing() -> None:
    f = Feed()
    f("p1", req("p1-1", "p1", task="map_area"), 0)
    before = f.c.digest(f.state)
    cases = [
        ("supervisor", HelpResponse("nope", "approve", "supervisor"), "no request 'nope'"),
        ("p2", HelpResponse("p1-1", "approve", "p2"), "not a supervisor"),
        # a merge can be answered with where the piece goes; a map area request cannot
        ("supervisor", HelpResponse("p1-1", "edit", "supervisor"), "approve or decline"),
        ("p1", req("p1-1", "p1"), "already used"),
        ("p1", req("p9-1", "p9"), "comes from 'p1'"),
    ]
    for source, body, why in cases:
        [err] = f(source, body, 1)
        assert isinstance(err, Error) and err.stage == "route" and why in err.reason, err
        assert err.rejected_id is not None
    assert f.c.digest(f.state) == before
    out = f("supervisor", HelpResponse("p1-1", "approve", "supervisor"), 2)
    assert any(isinstance(o, HelpResponse) for o in out)
    [err] = f("supervisor", HelpResponse("p1-1", "approve", "supervisor"), 3)
    assert isinstance(err, Error) and "already answered" in err.reason


def test_interventions_are_routed_by_target_kind() -> None:
    f = Feed()
    hello(f, "puzzle1", "puzzle")
    hello(f, "robot", "robot")
    [ok] = f("supervisor", Intervention("i1", "puzzle1", DeletePieces(3, (4, 5))), 1)
    assert isinstance(ok, Intervention) and ok.responder == "supervisor"
    [err] = f("supervisor", Intervention("i2", "puzzle1", CorrectPose(0, 0, 0)), 2)
    assert isinstance(err, Error) and "robot" in err.reason
    [err] = f("supervisor", Intervention("i3", "ghost", DeletePieces(1, (1,))), 3)
    assert isinstance(err, Error) and "no agent 'ghost'" in err.reason
    [err] = f("puzzle1", Intervention("i4", "robot", CorrectPose(0, 0, 0)), 4)
    assert isinstance(err, Error) and "only a supervisor" in err.reason
    edit = Intervention("i5", "coordinator", SetCells(np.zeros((1, 2), np.int32), True))
    assert f("supervisor", edit, 5) == []  # kept for the map mergers
    assert len(f.state.map_edits) == 1


def test_launch_puzzle_options_deal_the_images_to_k_agents() -> None:
    """`jisa launch --scenario puzzle --image A --image B --agents 3 --mode sc`: three
    puzzle agents in sc mode, dealt A, B, A; the coordinator and supervisor as always."""
    from coordinator.session.scenarios import scenario_with_puzzles

    sc = scenario_with_puzzles("puzzle", ["skimage:chelsea", "skimage:coffee"], 3, "sc")
    puzzles = [a for a in sc.agents if a.kind == "puzzle"]
    assert [a.agent_id for a in puzzles] == ["puzzle1", "puzzle2", "puzzle3"]
    assert {a.config["mode"] for a in puzzles} == {"sc"}
    assert {a.kind for a in sc.agents} == {"puzzle", "coordinator", "sim-supervisor"}
    tasks = [e for e in sc.initial_events(0) if e.KIND == "puzzle.task"]
    assert [t.name for t in tasks] == ["skimage:chelsea", "skimage:coffee",  # type: ignore[attr-defined]
                                       "skimage:chelsea"]
    assert sc.done_when == tuple((a.agent_id, "puzzle.solved") for a in puzzles)
    # agents on the same image get their own shuffles
    first, third = tasks[0].pieces, tasks[2].pieces  # type: ignore[attr-defined]
    assert first.shape == third.shape and not (first == third).all()
    full = scenario_with_puzzles("full", ["skimage:coffee"])
    assert [a.agent_id for a in full.agents if a.kind == "puzzle"] == ["puzzle1"]
    assert any(a.kind == "robot" for a in full.agents)
