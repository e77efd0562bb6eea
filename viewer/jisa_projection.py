"""Projectors of the lifecycle, the JISA interactions (requests, responses, time-outs,
interventions) and the puzzle agents' events. Registered on import."""

from __future__ import annotations

from typing import Any

import numpy as np
import rerun as rr

from agents.puzzle.render import cluster_layout, solution_layout, tile_layout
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
    SessionEnd,
    SessionStart,
)
from bus_schema.puzzle import PuzzleClusters, PuzzleSolved, PuzzleTask
from viewer.state import ViewState, jpeg, log_text, projects

# ------------------------------------------------------------------ lifecycle and JISA


@projects(AgentHello, AgentBye, AgentLost, SessionStart, SessionEnd, Gap, Error)
def _lifecycle(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    if isinstance(b, AgentHello):
        st.agents[e.source] = b.agent_kind
        log_text(rec, f"{e.source} ({b.agent_kind}) joined, seed {b.seed}", "DEBUG")
    elif isinstance(b, AgentBye):
        log_text(rec, f"{e.source} left: {b.reason}", "DEBUG")
    elif isinstance(b, AgentLost):
        log_text(rec, f"{b.agent_id} vanished without agent.bye (last seq {b.last_seq})", "ERROR")
    elif isinstance(b, SessionStart):
        log_text(rec, f"session {e.session} started: {b.scenario}, seed {b.seed}, agents "
                   f"{', '.join(b.agents)}")
    elif isinstance(b, SessionEnd):
        log_text(rec, f"session ended: {b.reason}", "INFO" if b.ok else "ERROR")
    elif isinstance(b, Gap):
        log_text(rec, f"gap: {b.gap_source} events {b.first_missing}..{b.last_missing} never "
                   "arrived", "WARN")
    elif isinstance(b, Error):
        log_text(rec, f"{e.source} rejected an input ({b.stage}): {b.reason}", "ERROR")


@projects(HelpRequest)
def _request(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, HelpRequest)
    if e.source == "coordinator":
        # Offered by reference (no payload or arrays): the review below is drawn from the
        # agent's own request, which may come before or after this in recording order.
        log_text(rec, f"offered to the supervisor: {b.request_id} ({b.task})", "DEBUG")
        return
    st.requests[b.request_id] = b
    log_text(rec, f"{b.requester} asks for help: {b.task} [{b.request_id}], {b.sc_metric} "
               f"{b.sc_value:.3g} < {b.sc_threshold:.3g}, no response: "
               f"{b.no_response_strategy}", "WARN")
    if b.requester in st.pieces:
        _review(rec, st, b)


@projects(HelpResponse)
def _response(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, HelpResponse)
    if e.source != "coordinator":
        return
    req = st.requests.get(b.request_id)
    log_text(rec, f"{b.responder} answered {b.request_id}: {b.decision}"
               + (f" {b.edit}" if b.edit else ""))
    if req is not None and req.requester in st.pieces:
        rec.log(f"puzzle/{req.requester}/review", rr.Clear(recursive=True))


@projects(HelpTimeout)
def _timeout(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, HelpTimeout)
    log_text(rec, f"no response to {b.request_id}: {b.strategy} -> {b.outcome}", "WARN")
    req = st.requests.get(b.request_id)
    if req is not None and b.outcome != "rerequest" and req.requester in st.pieces:
        rec.log(f"puzzle/{req.requester}/review", rr.Clear(recursive=True))


@projects(Intervention)
def _intervention(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, Intervention)
    # Routed interventions come from the coordinator; map edits stay with it, so those
    # are shown as the supervisor sent them.
    if e.source == "coordinator" or b.target == "coordinator":
        log_text(rec, f"intervention {b.intervention_id} by {b.responder or e.source} on "
                 f"{b.target}: {type(b.body).TYPE} {_describe(b.body)}")


def _describe(body: Any) -> str:
    fields = {k: v for k, v in vars(body).items() if not isinstance(v, np.ndarray)}
    return ", ".join(f"{k}={v}" for k, v in fields.items())


# ------------------------------------------------------------------ puzzles


@projects(PuzzleTask)
def _task(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, PuzzleTask)
    st.pieces[b.target] = b.pieces
    if b.target not in st.puzzles:
        st.puzzles.append(b.target)
    log_text(rec, f"{b.target} got a puzzle: {b.name}, {b.rows}x{b.cols} pieces of "
               f"{b.pieces.shape[1]} px")


@projects(PuzzleClusters)
def _clusters(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, PuzzleClusters)
    pieces = st.pieces.get(e.source)
    rec.log(f"puzzle/{e.source}/completion", rr.Scalars(b.completion))
    if pieces is None or len(b.layout) == 0:
        return
    main = cluster_layout(b.layout, int(np.argmax(np.bincount(b.layout[:, 0]))))
    rec.log(f"puzzle/{e.source}/assembly", jpeg(tile_layout(pieces, main)))


def _review(rec: rr.RecordingStream, st: ViewState, b: HelpRequest) -> None:
    pieces = st.pieces[b.requester]
    layout = b.arrays.get("layout")
    if layout is None:
        return
    layout = layout.astype(np.int64)
    p = pieces.shape[1]
    base = f"puzzle/{b.requester}/review"
    rec.log(base, jpeg(tile_layout(pieces, layout)))
    if b.task == "merge_approval":
        where = b.payload.get("location", {})
        mins = [[x * p, y * p] for y, x in where.values()]
        rec.log(f"{base}/pieces", rr.Boxes2D(mins=mins, sizes=[[p, p]] * len(mins),
                                             labels=list(where), colors=[255, 40, 40]))
    elif b.task == "trim_approval":
        f = b.payload["frame"]
        rec.log(f"{base}/frame", rr.Boxes2D(mins=[[f["x"] * p, f["y"] * p]],
                                            sizes=[[f["width"] * p, f["height"] * p]],
                                            labels=["trim frame"], colors=[40, 200, 255]))


@projects(PuzzleSolved)
def _solved(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, PuzzleSolved)
    pieces = st.pieces.get(e.source)
    if pieces is None:
        return
    rec.log(f"puzzle/{e.source}/solved",
            jpeg(tile_layout(pieces, solution_layout(b.grid, b.turns))))
    log_text(rec, f"{e.source} solved its puzzle: {b.merges} merges, {b.requests} requests")
