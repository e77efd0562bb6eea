"""A scripted supervisor: publishes a fixed list of events at given simulated times.

For experiments that need an intervention or an answer at a known moment ("delete
these pieces at t = 30 s", "answer request puzzle1-4 with decline"), and for the tests
that send a session deliberately bad input. It answers nothing by itself; give its id
to the coordinator's `supervisors` so that what it sends is routed like a person's.

Config: `script`, a list of `{"at_s": SECONDS, "kind": KIND, "body": {...}}`, the body
in its wire form (`jisa inspect` and `docs/events.md` show the fields), e.g.::

    {"at_s": 12.5, "kind": "intervention",
     "body": {"intervention_id": "s-1", "target": "puzzle1",
              "body": {"type": "puzzle.delete_pieces", "cluster": 7, "pieces": [40]}}}

Only `help.response` and `intervention` entries are allowed (what a supervisor sends);
their `responder` is the agent's own id (filled in when missing, refused when it names
someone else). Each entry is checked when the agent starts (a bad one is refused with
its index); each goes out at the first clock tick at or after its `at_s`, entries with
the same time in script order.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from bus_schema import Envelope, Event
from bus_schema.codec import dataclass_converter
from bus_schema.events import Clock, HelpResponse, Intervention

#: What a script may send: what a supervisor sends.
SCRIPTABLE: dict[str, type[Event]] = {HelpResponse.KIND: HelpResponse,
                                      Intervention.KIND: Intervention}


@dataclass
class ScriptedState:
    agent_id: str
    script: list[tuple[int, Event]]
    sent: int = 0


def parse_script(entries: Any, agent_id: str) -> list[tuple[int, Event]]:
    """`(at_ns, event)` per entry, in script order; ValueError names a bad entry."""
    if not isinstance(entries, list):
        raise ValueError("script must be a list of {at_s, kind, body} entries")
    out: list[tuple[int, Event]] = []
    for i, entry in enumerate(entries):
        where = f"script[{i}]"
        if not isinstance(entry, dict) or set(entry) != {"at_s", "kind", "body"}:
            raise ValueError(f"{where} must have exactly the keys at_s, kind and body")
        at_s = entry["at_s"]
        if isinstance(at_s, bool) or not isinstance(at_s, int | float) or not at_s >= 0:
            raise ValueError(f"{where}.at_s must be a number of seconds >= 0, not {at_s!r}")
        kind = entry["kind"]
        cls = SCRIPTABLE.get(kind)
        if cls is None:
            raise ValueError(f"{where}.kind must be one of {', '.join(SCRIPTABLE)}, not "
                             f"{kind!r}")
        if not isinstance(entry["body"], dict):
            raise ValueError(f"{where}.body must be a map of the event's fields")
        body = {"responder": agent_id, **entry["body"]}
        if body["responder"] != agent_id:
            raise ValueError(f"{where}.body.responder must be this agent ({agent_id!r}), "
                             f"not {body['responder']!r}")
        try:
            event = dataclass_converter(cls)[1](body, kind)
        except Exception as exc:  # the codec's FieldError and friends
            raise ValueError(f"{where}: {exc}") from None
        out.append((round(float(at_s) * 1e9), event))
    return sorted(out, key=lambda entry: entry[0])  # stable: ties keep script order


class ScriptedSupervisor:
    kind = "scripted"
    wants_clock = True

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> ScriptedState:
        return ScriptedState(agent_id, parse_script(config.get("script", []), agent_id))

    def subscriptions(self, session: str, agent_id: str, config: Mapping[str, Any]
                      ) -> Sequence[str]:
        return ()

    def step(self, state: ScriptedState, env: Envelope
             ) -> tuple[ScriptedState, Sequence[Event]]:
        if not isinstance(env.body, Clock):
            return state, ()
        out: list[Event] = []
        while state.sent < len(state.script) and state.script[state.sent][0] <= env.stamp_ns:
            out.append(state.script[state.sent][1])
            state.sent += 1
        return state, out

    def digest(self, state: ScriptedState) -> str:
        return hashlib.sha256(f"{state.sent}/{len(state.script)}".encode()).hexdigest()[:16]
