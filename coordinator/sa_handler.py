"""The SA-interaction handler's routing rules (paper: "SA-Interaction handler"): which
intervention may go to which kind of agent. Interventions come from a supervisor at any
time; the coordinator validates the sender and the target and forwards them to the
agent that owns the target (map edits stay with the coordinator's map mergers)."""

from __future__ import annotations

from bus_schema.interventions import (
    CorrectPose,
    DeletePieces,
    DrawLine,
    FreeRegion,
    HeadsetMapper,
    SetCells,
)

# agent kind -> intervention types it accepts
ROUTES: dict[str, frozenset[str]] = {
    "puzzle": frozenset({DeletePieces.TYPE}),
    "robot": frozenset({CorrectPose.TYPE}),
    "arhmd": frozenset({HeadsetMapper.TYPE}),
    "coordinator": frozenset({SetCells.TYPE, DrawLine.TYPE, FreeRegion.TYPE}),
}


def route_error(body_type: str, target: str, target_kind: str | None) -> str | None:
    """Why this intervention cannot be routed, or None when it can."""
    if target_kind is None:
        return f"no agent {target!r} in this session"
    allowed = ROUTES.get(target_kind, frozenset())
    if body_type not in allowed:
        kinds = sorted(k for k, v in ROUTES.items() if body_type in v)
        return (f"a {body_type} intervention cannot go to {target!r} (a {target_kind} agent); "
                f"it goes to: {', '.join(kinds) or 'nobody'}")
    return None
