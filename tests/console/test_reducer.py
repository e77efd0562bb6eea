"""The console supervisor's reducer and the validation of the page's messages, without a
bus or a browser."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.supervisor.console.protocol import (
    Delete,
    ProtocolError,
    Respond,
    SetAvailability,
    UiAction,
    parse_message,
)
from agents.supervisor.console.reducer import ConsoleState, ConsoleSupervisor
from agents.supervisor.console.view import ImageCache, snapshot
from bus_schema import Envelope, Event
from bus_schema.events import (
    Error,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
    SessionStart,
    SupervisorAvailability,
    offer_of,
)
from bus_schema.interventions import DeletePieces
from bus_schema.puzzle import PuzzleClusters, PuzzleTask


class Feed:
    def __init__(self) -> None:
        self.r = ConsoleSupervisor()
        self.state: ConsoleState = self.r.init("supervisor", {}, 0)
        self.seq = 0
        self.t = 0

    def send(self, body: Event, source: str = "coordinator", at: int | None = None) -> None:
        self.seq += 1
        self.t = at if at is not None else self.t + 1_000_000
        self.state, out = self.r.step(self.state, Envelope("s", source, self.seq, self.t, body))
        assert list(out) == []

    def offer(self, req: HelpRequest, at: int | None = None) -> None:
        """The agent's own request, then the coordinator's offer of it (by reference)."""
        self.send(req, req.requester, at)
        self.send(offer_of(req))

    def act(self, action: UiAction) -> tuple[list[Event], str | None]:
        self.state, out, why = self.r.act(self.state, action, self.t)
        return out, why


def _merge(rid: str = "puzzle1-1", requester: str = "puzzle1") -> HelpRequest:
    layout = np.array([[0, 0, 0, 0], [1, 0, 1, 0]], dtype=np.int32)
    return HelpRequest(rid, requester, "merge_approval", "glcm_entropy", 1.0, 2.25,
                       "timeout_default", 10_000_000_000, True, "approve",
                       payload={"pieces": [0, 1], "location": {"0": [0, 0], "1": [0, 1]}},
                       arrays={"layout": layout, "image": np.zeros((4, 8, 3), np.uint8)})


def _trim(rid: str = "puzzle1-2") -> HelpRequest:
    return HelpRequest(rid, "puzzle1", "trim_approval", "none", 0.0, 0.0, "timeout_default",
                       30_000_000_000, True, "approve",
                       payload={"frame": {"y": 0, "x": 0, "height": 2, "width": 3, "turns": 0}})


def _puzzle(f: Feed, phase: str = "assembling") -> None:
    f.send(PuzzleTask("puzzle1", "x", 2, 3, np.zeros((6, 4, 4, 3), np.uint8)), "launcher")
    layout = np.array([[5, 0, 0, 0, 0], [5, 1, 0, 1, 0], [7, 2, 0, 0, 1]], dtype=np.int32)
    f.send(PuzzleClusters(phase, 1, 2 / 3, layout), "puzzle1")


def test_offered_request_is_answered_once() -> None:
    f = Feed()
    f.send(_merge(), "puzzle1", at=1_000_000_000)
    f.send(offer_of(_merge()), at=3_000_000_000)
    o = f.state.pending["puzzle1-1"]
    assert o.deadline_ns == 11_000_000_000  # the no-response clock starts at arrival
    out, why = f.act(Respond("puzzle1-1", "approve"))
    assert why is None and out == [HelpResponse("puzzle1-1", "approve", "supervisor")]
    out, why = f.act(Respond("puzzle1-1", "decline"))
    assert out == [] and why is not None and "already answered" in why
    f.send(HelpResponse("puzzle1-1", "approve", "supervisor"))
    assert "puzzle1-1" not in f.state.pending
    out, why = f.act(Respond("puzzle1-1", "approve"))
    assert out == [] and why is not None and "already answered approve" in why


def test_an_offer_shows_the_agents_own_request_and_waits_for_it() -> None:
    f = Feed()
    f.offer(_merge())
    o = f.state.pending["puzzle1-1"]
    assert o.request.arrays["layout"].shape == (2, 4) and o.request.payload["pieces"] == [0, 1]
    f.send(HelpResponse("puzzle1-1", "approve", "supervisor"))
    assert not f.state.originals  # closed: dropped
    # Not in lockstep, an offer can overtake the request it refers to: it is held, with
    # no error, and shown when the request arrives.
    f.seq += 1
    f.state, out = f.r.step(f.state, Envelope("s", "coordinator", f.seq, f.t,
                                              offer_of(_merge("puzzle1-9"))))
    assert out == () and "puzzle1-9" not in f.state.pending
    assert "shown when the request itself arrives" in f.state.log[-1]["text"]
    f.send(_merge("puzzle1-9"), "puzzle1")
    assert f.state.pending["puzzle1-9"].request.payload["pieces"] == [0, 1]
    assert not f.state.early_offers
    # A held offer whose request is closed first is dropped with it.
    f.seq += 1
    f.state, out = f.r.step(f.state, Envelope("s", "coordinator", f.seq, f.t,
                                              offer_of(_merge("puzzle1-10"))))
    f.send(HelpTimeout("puzzle1-10", "timeout_default", "approve"))
    assert not f.state.early_offers and "puzzle1-10" not in f.state.pending


def test_a_decision_after_the_time_out_changes_nothing() -> None:
    f = Feed()
    f.offer(_merge())
    f.send(HelpTimeout("puzzle1-1", "timeout_default", "approve"))
    before = f.r.digest(f.state)
    out, why = f.act(Respond("puzzle1-1", "decline"))
    assert out == [] and why is not None and "timed out" in why
    assert f.r.digest(f.state) == before
    out, why = f.act(Respond("nope", "approve"))
    assert out == [] and why is not None and "no pending request" in why


def test_decisions_must_fit_the_task() -> None:
    f = Feed()
    f.offer(_merge())
    f.offer(_trim())
    assert f.act(Respond("puzzle1-1", "edit", {"y": 0, "x": 0, "turns": 0}))[0] == []
    assert f.act(Respond("puzzle1-2", "decline"))[0] == []
    out, why = f.act(Respond("puzzle1-2", "edit", {"y": 1, "x": 0, "turns": 1}))
    assert why is None
    assert out == [HelpResponse("puzzle1-2", "edit", "supervisor",
                                edit={"y": 1, "x": 0, "turns": 1})]


def test_deletions_are_checked_against_the_last_clusters() -> None:
    f = Feed()
    assert f.act(Delete("puzzle1", 5, (0,)))[1] is not None  # nothing seen yet
    _puzzle(f)
    out, why = f.act(Delete("puzzle1", 5, (1,)))
    assert why is None
    assert out == [Intervention("supervisor-iv1", "puzzle1", DeletePieces(5, (1,)),
                                "supervisor")]
    out, why = f.act(Delete("puzzle1", 5, (1, 2)))
    assert out == [] and why is not None and "[2] are not in cluster 5" in why
    assert f.act(Delete("puzzle1", 9, (1,)))[1] == "puzzle1 has no cluster 9"
    layout = f.state.puzzles["puzzle1"].layout
    f.send(PuzzleClusters("awaiting_trim", 1, 1.0, layout), "puzzle1")
    assert f.act(Delete("puzzle1", 5, (1,)))[1] is None  # the agent applies it after
    f.send(PuzzleClusters("solved", 1, 1.0, layout), "puzzle1")
    assert "no deletions while solved" in str(f.act(Delete("puzzle1", 5, (1,)))[1])


def test_errors_addressed_to_the_console_are_logged() -> None:
    f = Feed()
    f.send(Error("route", "RouteError", "response rejected: request 'x' was already timed out",
                 "jisa/s/supervisor/help_response", ("supervisor", 3)))
    f.send(Error("route", "RouteError", "not mine", "", ("other", 1)), source="elsewhere")
    assert [e["level"] for e in f.state.log] == ["error"]
    assert "your event help_response" in f.state.log[0]["text"]


def test_snapshot_lists_requests_in_priority_order_with_countdowns() -> None:
    f = Feed()
    _puzzle(f, "awaiting_merge")
    f.offer(_merge("puzzle1-1"), at=2_000_000_000)
    f.offer(HelpRequest(**{**_merge("puzzle2-1", "puzzle2").__dict__, "blocking": False}),
            at=1_000_000_000)
    snap = snapshot(f.state, 4_000_000_000, ImageCache())
    json.dumps(snap)
    assert [r["request_id"] for r in snap["pending"]] == ["puzzle1-1", "puzzle2-1"]
    assert snap["pending"][0]["remaining_s"] == 8.0 and snap["pending"][0]["grid"] == [1, 2]
    (p,) = snap["puzzles"]
    assert p["cluster"] == 5 and p["cells"] == [[0, 0, 0], [1, 0, 1]] and p["image"]


@pytest.mark.parametrize(("text", "why"), [
    ("{not json", "not JSON"),
    ("[1, 2]", "JSON object"),
    ('{"op": "launch"}', "unknown op"),
    ('{"op": "respond", "decision": "approve"}', "request_id"),
    ('{"op": "respond", "request_id": "r", "decision": "maybe"}', "decision must be"),
    ('{"op": "respond", "request_id": "r", "decision": "edit"}', "needs 'edit'"),
    ('{"op": "respond", "request_id": "r", "decision": "edit", '
     '"edit": {"y": 0, "x": 0, "turns": 7}}', "turns must be 0..3"),
    ('{"op": "respond", "request_id": "r", "decision": "edit", '
     '"edit": {"y": true, "x": 0, "turns": 0}}', "'y' must be an integer"),
    ('{"op": "respond", "request_id": "r", "decision": "approve", "edit": {"y": 1}}',
     "only an edit"),
    ('{"op": "delete", "target": "p", "cluster": 1, "pieces": []}', "non-empty list"),
    ('{"op": "delete", "target": "p", "cluster": "1", "pieces": [1]}', "'cluster' must be"),
    ("x" * 70_000, "bytes (at most"),
    ('{"op": "availability"}', "needs exactly 'state'"),
    ('{"op": "availability", "state": "gone"}', "'state' must be away or present"),
    ('{"op": "availability", "state": true}', "'state' must be away or present"),
    ('{"op": "availability", "state": "away", "reason": "lunch"}', "needs exactly 'state'"),
])
def test_malformed_messages_are_refused_with_a_reason(text: str, why: str) -> None:
    with pytest.raises(ProtocolError, match=why.replace("(", r"\(").replace(".", r"\.")):
        parse_message(text)


def test_well_formed_messages() -> None:
    assert parse_message('{"op": "respond", "request_id": "r", "decision": "decline"}') == \
        Respond("r", "decline")
    assert parse_message('{"op": "respond", "request_id": "r", "decision": "edit", '
                         '"edit": {"y": -1, "x": 2, "turns": 3}}') == \
        Respond("r", "edit", {"y": -1, "x": 2, "turns": 3})
    assert parse_message('{"op": "delete", "target": "p", "cluster": 1, "pieces": [3, 2, 3]}'
                         ) == Delete("p", 1, (2, 3))
    assert parse_message('{"op": "availability", "state": "away"}') == SetAvailability("away")
    assert parse_message('{"op": "availability", "state": "present"}') == \
        SetAvailability("present")


def test_the_coordinators_estimate_of_this_person_is_kept_and_shown() -> None:
    f = Feed()
    snap = snapshot(f.state, 0, ImageCache())
    assert snap["you"]["state"] == "present" and snap["you"]["said"] is None  # until told
    f.send(SupervisorAvailability("supervisor", "away", "no answer to puzzle1-1 in 3 s"),
           at=5_000_000_000)
    p = f.state.presence["supervisor"]
    assert (p.state, p.reason, p.since_ns) == ("away", "no answer to puzzle1-1 in 3 s",
                                               5_000_000_000)
    assert f.state.log[-1]["level"] == "away"
    assert "think you are away (no answer to puzzle1-1 in 3 s): they go on alone" in \
        f.state.log[-1]["text"]
    snap = snapshot(f.state, 7_000_000_000, ImageCache())
    assert snap["you"]["state"] == "away" and snap["you"]["for_s"] == 2.0
    # only the coordinator's word is its estimate; another supervisor's is shown as theirs
    f.send(SupervisorAvailability("supervisor", "present", "back"), source="supervisor2")
    assert f.state.presence["supervisor"].state == "away"
    f.send(SupervisorAvailability("supervisor2", "away", "stepped away"))
    assert f.state.presence["supervisor2"].state == "away"
    assert "supervisor2 is away" in f.state.log[-1]["text"]
    f.send(SupervisorAvailability("supervisor", "present", "answered puzzle1-3"))
    assert snapshot(f.state, f.t, ImageCache())["you"]["state"] == "present"


def test_step_away_and_back_are_events_for_the_coordinator() -> None:
    f = Feed()
    out, why = f.act(SetAvailability("present"))
    assert out == [] and why == "the agents already think you are present: nothing sent"
    out, why = f.act(SetAvailability("away"))
    assert why is None
    assert out == [SupervisorAvailability("supervisor", "away", "stepped away")]
    # said, not yet taken: the page shows it, and saying it again sends nothing
    assert snapshot(f.state, f.t, ImageCache())["you"]["said"] == "away"
    out, why = f.act(SetAvailability("away"))
    assert out == [] and why == "you already said you are away: nothing sent"
    f.send(SupervisorAvailability("supervisor", "away", "stepped away"))
    assert f.state.presence["supervisor"].said is None
    out, why = f.act(SetAvailability("away"))
    assert out == [] and why == "the agents already think you are away: nothing sent"
    out, why = f.act(SetAvailability("present"))
    assert why is None and out == [SupervisorAvailability("supervisor", "present", "back")]
    assert [e["text"] for e in f.state.log if e["level"] == "you"] == [
        "availability: stepped away", "availability: back"]


def test_what_the_persons_time_bought_each_agent() -> None:
    f = Feed()
    f.send(SessionStart("puzzle", 0, ("coordinator", "puzzle1", "puzzle2", "supervisor"),
                        {"agent_kinds": {"puzzle1": "puzzle", "puzzle2": "puzzle",
                                         "supervisor": "console"}}), "launcher")
    f.send(_merge("puzzle1-1"), "puzzle1", at=1_000_000_000)
    f.send(offer_of(_merge("puzzle1-1")), at=2_000_000_000)  # reaches the console at 2 s
    f.t = 5_000_000_000
    assert f.act(Respond("puzzle1-1", "approve"))[1] is None  # answered at 5 s
    f.send(HelpResponse("puzzle1-1", "approve", "supervisor"), at=5_100_000_000)
    # offered again (rerequest) keeps the first offer's time
    f.send(_merge("puzzle1-2"), "puzzle1", at=6_000_000_000)
    f.send(offer_of(_merge("puzzle1-2")), at=6_000_000_000)
    f.send(HelpTimeout("puzzle1-2", "rerequest", "rerequest"), at=7_000_000_000)
    f.send(offer_of(_merge("puzzle1-2")), at=7_000_000_000)
    assert f.state.pending["puzzle1-2"].offered_ns == 6_000_000_000
    f.t = 7_500_000_000
    assert f.act(Respond("puzzle1-2", "decline"))[1] is None
    f.send(HelpResponse("puzzle1-2", "decline", "supervisor"), at=7_600_000_000)
    # another supervisor's answer is not this person's time; a time-out and a request
    # closed unoffered (the supervisors away) went on without them
    f.send(_merge("puzzle2-1", "puzzle2"), "puzzle2")
    f.send(offer_of(_merge("puzzle2-1", "puzzle2")))
    f.send(HelpResponse("puzzle2-1", "approve", "supervisor2"))
    f.send(_merge("puzzle2-2", "puzzle2"), "puzzle2")
    f.send(offer_of(_merge("puzzle2-2", "puzzle2")))
    f.send(HelpTimeout("puzzle2-2", "timeout_default", "approve"))
    f.send(_merge("puzzle2-3", "puzzle2"), "puzzle2")
    f.send(HelpTimeout("puzzle2-3", "timeout_default", "approve"))
    # a decision the coordinator rejected (timed out meanwhile) counts as not answered
    f.send(_merge("puzzle1-3"), "puzzle1")
    f.send(offer_of(_merge("puzzle1-3")))
    assert f.act(Respond("puzzle1-3", "approve"))[1] is None
    f.send(HelpTimeout("puzzle1-3", "timeout_default", "approve"))
    s1, s2 = f.state.served["puzzle1"], f.state.served["puzzle2"]
    assert (s1.answered, s1.spent_ns, s1.alone) == (2, 3_000_000_000 + 1_500_000_000, 1)
    assert (s2.answered, s2.spent_ns, s2.alone) == (0, 0, 2)
    assert not f.state.requesters and not f.state.sent_ns  # nothing open is left behind
    snap = snapshot(f.state, f.t, ImageCache())
    json.dumps(snap)
    rows = {a["id"]: a for a in snap["agents"]}
    assert (rows["puzzle1"]["answered"], rows["puzzle1"]["spent_s"],
            rows["puzzle1"]["alone"]) == (2, 4.5, 1)
    assert (rows["puzzle2"]["answered"], rows["puzzle2"]["alone"]) == (0, 2)
    assert rows["supervisor"]["availability"]["state"] == "present"
    assert (snap["you"]["answered"], snap["you"]["spent_s"], snap["you"]["alone"]) == \
        (2, 4.5, 3)
