"""`jisa inspect`: what a recording contains, and the session folded into state at a
given time. Application state (maps, clusters) is folded by the projections that
register in `FOLDS`; this module knows only the shared event kinds."""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bus_schema import Envelope
from bus_schema.events import (
    AgentBye,
    AgentHello,
    AgentLost,
    Error,
    Gap,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
)


@dataclass
class SessionDigest:
    """What `jisa inspect` prints: the session's shared events, summarised."""

    agents: dict[str, dict[str, Any]] = field(default_factory=dict)
    events_by_kind: Counter[str] = field(default_factory=Counter)
    requests: dict[str, Counter[str]] = field(default_factory=lambda: defaultdict(Counter))
    interventions: Counter[str] = field(default_factory=Counter)
    gaps: list[dict[str, Any]] = field(default_factory=list)
    errors: list[dict[str, Any]] = field(default_factory=list)
    last_stamp_ns: int = 0

    def to_json(self) -> dict[str, Any]:
        return {
            "agents": self.agents, "events_by_kind": dict(sorted(self.events_by_kind.items())),
            "requests": {t: dict(c) for t, c in sorted(self.requests.items())},
            "interventions": dict(self.interventions), "gaps": self.gaps,
            "errors": self.errors, "sim_seconds": self.last_stamp_ns / 1e9,
        }


Fold = Callable[[Iterable[Envelope], Path], dict[str, Any]]
"""An application fold: given the events up to the chosen time, write its images to the
directory and return what goes into the JSON summary."""

FOLDS: dict[str, Fold] = {}


def digest_session(events: Iterable[Envelope]) -> SessionDigest:
    d = SessionDigest()
    task_of: dict[str, str] = {}
    outcome: dict[str, str] = {}
    interventions: set[str] = set()
    for e in events:
        d.events_by_kind[e.kind] += 1
        d.last_stamp_ns = max(d.last_stamp_ns, e.stamp_ns)
        b = e.body
        if isinstance(b, AgentHello):
            d.agents[e.source] = {"kind": b.agent_kind, "seed": b.seed, "outputs": 0,
                                  "ended": "running", "code_version": b.code_version}
        elif isinstance(b, AgentBye) and e.source in d.agents:
            d.agents[e.source]["ended"] = f"bye ({b.reason})"
        elif isinstance(b, AgentLost) and b.agent_id in d.agents:
            d.agents[b.agent_id]["ended"] = "lost (no agent.bye)"
        elif isinstance(b, HelpRequest) and b.request_id not in task_of:
            task_of[b.request_id] = b.task
            outcome[b.request_id] = "pending"
        elif isinstance(b, HelpResponse) and b.request_id in task_of:
            outcome[b.request_id] = b.decision
        elif isinstance(b, HelpTimeout) and b.request_id in task_of:
            if outcome.get(b.request_id) == "pending":
                outcome[b.request_id] = f"timeout:{b.outcome}"
        elif isinstance(b, Intervention) and b.intervention_id not in interventions:
            # The coordinator routes an intervention on to its target under the same
            # id: one decision of the supervisor, counted once.
            interventions.add(b.intervention_id)
            d.interventions[type(b.body).TYPE] += 1
        elif isinstance(b, Gap):
            d.gaps.append({"source": b.gap_source, "first": b.first_missing,
                           "last": b.last_missing})
        elif isinstance(b, Error):
            d.errors.append({"source": e.source, "stage": b.stage, "type": b.error_type,
                             "reason": b.reason})
        if e.source in d.agents:
            d.agents[e.source]["outputs"] += 1
    for rid, task in task_of.items():
        d.requests[task][outcome[rid]] += 1
    return d
