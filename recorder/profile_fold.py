"""The supervisor's answer profile after a session: the starting profile updated with
every answer of the recording, in recorded order (`agents.interaction.profile`). What
`jisa launch --profile FILE` writes back, so the next session starts from it."""

from __future__ import annotations

import copy
from collections.abc import Collection, Mapping, Sequence

from agents.interaction.profile import AnswerProfile, changed
from bus_schema import Envelope
from bus_schema.events import COORDINATOR, AgentHello, HelpRequest, HelpResponse


def changed_default(request: HelpRequest, decision: str) -> bool:
    """Whether an answer changed what the requester would have done alone."""
    return changed(request.task, decision, request.default_decision)


def predicted_change(request: HelpRequest) -> float | None:
    """The requester's own probability that the answer changes its choice, where its
    rule gives one (the puzzle agent's `p_error`)."""
    return float(request.sc_value) if request.sc_metric == "p_error" else None


def learned_profile(events: Sequence[Envelope], start: AnswerProfile,
                    learns: Mapping[str, Collection[str]] | None = None) -> AnswerProfile:
    """`start` updated with each answer the coordinator passed on, in recorded order
    (the profile is of the person who supervised the session, whatever their agent id;
    `start.supervisor` names them). `learns`: agent kind -> the tasks it learns from;
    only those requests of those agents count (what an agent starts from next time is
    what it learns from)."""
    out = copy.deepcopy(start)
    kind_of = {e.source: e.body.agent_kind for e in events if isinstance(e.body, AgentHello)}
    # Every request first: a recording is in order of arrival, and the coordinator's
    # answer may be recorded before the request it answers (`recorder.request_waits`).
    asked: dict[str, HelpRequest] = {}
    for e in events:
        b = e.body
        if isinstance(b, HelpRequest) and e.source != COORDINATOR and \
                (learns is None or b.task in learns.get(kind_of.get(e.source, ""), ())):
            asked.setdefault(b.request_id, b)
    for e in events:
        b = e.body
        if isinstance(b, HelpResponse) and e.source == COORDINATOR and \
                b.request_id in asked:
            req = asked.pop(b.request_id)
            out.update(req.task, changed_default(req, b.decision), predicted_change(req))
    return out
