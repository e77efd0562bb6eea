"""The scripted supervisor: its script is checked up front, and each entry goes out at
the first clock tick at or after its time, in order."""

from __future__ import annotations

import pytest

from agents.supervisor.scripted import ScriptedSupervisor, parse_script
from bus_schema import Envelope
from bus_schema.events import Clock, HelpResponse, Intervention
from bus_schema.interventions import DeletePieces

SCRIPT = [
    {"at_s": 1.0, "kind": "help.response", "body": {"request_id": "p-1", "decision": "approve"}},
    {"at_s": 0.5, "kind": "intervention",
     "body": {"intervention_id": "i", "target": "p",
              "body": {"type": "puzzle.delete_pieces", "cluster": 2, "pieces": [3]}}},
]


def _tick(agent: ScriptedSupervisor, state: object, t_s: float) -> list[object]:
    _, out = agent.step(state, Envelope("s", "launcher", 1, int(t_s * 1e9),  # type: ignore[arg-type]
                                        Clock(int(t_s * 1e9), 1)))
    return list(out)


def test_entries_go_out_in_order_at_their_time() -> None:
    agent = ScriptedSupervisor()
    state = agent.init("me", {"script": SCRIPT}, 0)
    assert _tick(agent, state, 0.4) == []
    assert _tick(agent, state, 0.9) == [Intervention("i", "p", DeletePieces(2, (3,)), "me")]
    assert _tick(agent, state, 1.0) == [HelpResponse("p-1", "approve", "me")]
    assert _tick(agent, state, 5.0) == []


def test_entries_due_at_one_tick_go_out_in_script_order() -> None:
    agent = ScriptedSupervisor()
    script = [{**SCRIPT[0], "at_s": 0.5}, SCRIPT[1]]
    state = agent.init("me", {"script": script}, 0)
    assert [e.KIND for e in _tick(agent, state, 2.0)] == ["help.response",  # type: ignore[attr-defined]
                                                          "intervention"]


@pytest.mark.parametrize(("script", "message"), [
    ({"at_s": 1}, "must be a list"),
    ([{"at_s": 1, "kind": "help.response"}], "script[0] must have exactly"),
    ([{"at_s": -1, "kind": "help.response", "body": {}}], "script[0].at_s"),
    ([{"at_s": 1, "kind": "no.such", "body": {}}], "kind must be one of"),
    ([{"at_s": 1, "kind": "session.end", "body": {}}], "kind must be one of"),
    ([{"at_s": 1, "kind": "help.response",
       "body": {"request_id": "x", "decision": "approve", "responder": "boss"}}],
     "responder must be this agent"),
    ([{"at_s": 1, "kind": "help.response", "body": {"request_id": "x"}}], "script[0]:"),
    ([{"at_s": 1, "kind": "help.response",
       "body": {"request_id": "x", "decision": "maybe"}}], "script[0]:"),
])
def test_a_bad_script_is_refused_with_the_entry(script: object, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_script(script, "me")
