"""The text log of a recording: one (level, line) per event that a person reading the
session's log wants to see (lifecycle, requests, answers, time-outs, interventions,
errors, gaps, puzzles and SLAM runs finished). The Foxglove export's `/log` and the ROS 2
export's `/rosout` carry these lines; levels are DEBUG, INFO, WARNING and ERROR."""

from __future__ import annotations

from typing import Any

import numpy as np

from bus_schema import Envelope, Event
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
    SessionEnd,
    SessionStart,
)
from bus_schema.puzzle import PuzzleSolved, PuzzleTask
from bus_schema.slam import SlamFinished


def _describe(body: Any) -> str:
    fields = {k: v for k, v in vars(body).items() if not isinstance(v, np.ndarray)}
    return ", ".join(f"{k}={v}" for k, v in fields.items())


def log_line(e: Envelope) -> tuple[str, str] | None:
    """(level, line) of the text log for an event, or None for an event the log leaves
    out (the coordinator's copies of what an agent said are logged once)."""
    b: Event = e.body
    if isinstance(b, AgentHello):
        return "DEBUG", f"{e.source} ({b.agent_kind}) joined, seed {b.seed}"
    if isinstance(b, AgentBye):
        return "DEBUG", f"{e.source} left: {b.reason}"
    if isinstance(b, AgentLost):
        return "ERROR", f"{b.agent_id} vanished without agent.bye (last seq {b.last_seq})"
    if isinstance(b, SessionStart):
        return "INFO", (f"session {e.session} started: {b.scenario}, seed {b.seed}, "
                        f"agents {', '.join(b.agents)}")
    if isinstance(b, SessionEnd):
        return ("INFO" if b.ok else "ERROR"), f"session ended: {b.reason}"
    if isinstance(b, Gap):
        return "WARNING", (f"gap: {b.gap_source} events {b.first_missing}.."
                           f"{b.last_missing} never arrived")
    if isinstance(b, Error):
        return "ERROR", f"{e.source} rejected an input ({b.stage}): {b.reason}"
    if isinstance(b, HelpRequest):
        if e.source == "coordinator":
            return "DEBUG", f"offered to the supervisor: {b.request_id} ({b.task})"
        return "WARNING", (f"{b.requester} asks for help: {b.task} [{b.request_id}], "
                           f"{b.sc_metric} {b.sc_value:.3g} < {b.sc_threshold:.3g}, "
                           f"no response: {b.no_response_strategy}")
    if isinstance(b, HelpResponse):
        if e.source != "coordinator":
            return None
        return "INFO", (f"{b.responder} answered {b.request_id}: {b.decision}"
                        + (f" {b.edit}" if b.edit else ""))
    if isinstance(b, HelpTimeout):
        return "WARNING", f"no response to {b.request_id}: {b.strategy} -> {b.outcome}"
    if isinstance(b, Intervention):
        if e.source != "coordinator" and b.target != "coordinator":
            return None
        return "INFO", (f"intervention {b.intervention_id} by {b.responder or e.source} "
                        f"on {b.target}: {type(b.body).TYPE} {_describe(b.body)}")
    if isinstance(b, PuzzleTask):
        return "INFO", (f"{b.target} got a puzzle: {b.name}, {b.rows}x{b.cols} pieces "
                        f"of {b.pieces.shape[1]} px")
    if isinstance(b, PuzzleSolved):
        return "INFO", (f"{e.source} solved its puzzle: {b.merges} merges, "
                        f"{b.requests} requests")
    if isinstance(b, SlamFinished):
        return "INFO", (f"{e.source} finished: {b.reached} goal(s) reached, "
                        f"{b.unreachable} unreachable" + (f" ({b.detail})" if b.detail
                                                           else ""))
    return None
