"""When the supervisors were taken to be away: a fold of the coordinator's
`supervisor.availability` events (its estimate, and what the supervisors said of
themselves, which it repeats). Times are simulated seconds."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from bus_schema import Envelope
from bus_schema.events import COORDINATOR, AgentHello, HelpTimeout, SupervisorAvailability


def away_spans(events: Sequence[Envelope]) -> dict[str, list[dict[str, Any]]]:
    """Per supervisor, its absences as the coordinator saw them: start, end (None while
    still away when the recording ends) and the reason."""
    out: dict[str, list[dict[str, Any]]] = {}
    for e in events:
        b = e.body
        if e.source != COORDINATOR or not isinstance(b, SupervisorAvailability):
            continue
        spans = out.setdefault(b.supervisor, [])
        if b.state == "away" and (not spans or spans[-1]["end_s"] is not None):
            spans.append({"start_s": round(e.stamp_ns / 1e9, 3), "end_s": None,
                          "reason": b.reason})
        elif b.state == "present" and spans and spans[-1]["end_s"] is None:
            spans[-1]["end_s"] = round(e.stamp_ns / 1e9, 3)
            spans[-1]["back"] = b.reason
    return out


def availability_summary(events: Sequence[Envelope]) -> dict[str, Any]:
    """For summary.json: the absences, how long the supervisors (all of them: the team
    the coordinator asks) were away, and how many requests the coordinator closed with
    their default because nobody was there."""
    spans = away_spans(events)
    end_ns = max((e.stamp_ns for e in events), default=0)
    team = next((frozenset(e.body.config.get("supervisors", ("supervisor",)))
                 for e in events if e.source == COORDINATOR
                 and isinstance(e.body, AgentHello) and isinstance(e.body.config, dict)),
                frozenset({"supervisor"}))
    away: set[str] = set()
    closed, team_away_ns, since = 0, 0, None
    for e in events:
        b = e.body
        if e.source != COORDINATOR:
            continue
        if isinstance(b, SupervisorAvailability):
            (away.add if b.state == "away" else away.discard)(b.supervisor)
            if team <= away and since is None:
                since = e.stamp_ns
            elif not team <= away and since is not None:
                team_away_ns, since = team_away_ns + e.stamp_ns - since, None
        elif isinstance(b, HelpTimeout) and team <= away and b.outcome != "rerequest":
            closed += 1
    if since is not None:
        team_away_ns += end_ns - since
    return {"away": spans, "away_s": round(team_away_ns / 1e9, 3),
            "closed_while_away": closed}
