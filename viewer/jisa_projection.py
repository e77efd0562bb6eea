"""Projectors of the lifecycle, the JISA interactions (requests, responses, time-outs,
interventions) and the puzzle agents' events. Registered on import."""

from __future__ import annotations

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
from bus_schema.tasks import MERGE_APPROVAL, TRIM_APPROVAL
from viewer.log_lines import log_line
from viewer.state import ViewState, jpeg, log_text, projects

# ------------------------------------------------------------------ lifecycle and JISA


@projects(AgentHello, AgentBye, AgentLost, SessionStart, SessionEnd, Gap, Error)
def _lifecycle(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    if isinstance(e.body, AgentHello):
        st.agents[e.source] = e.body.agent_kind
    _log(rec, e)


@projects(HelpRequest)
def _request(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, HelpRequest)
    _log(rec, e)
    if e.source == "coordinator":
        # Offered by reference (no payload or arrays): the review below is drawn from the
        # agent's own request, which may come before or after this in recording order.
        return
    st.requests[b.request_id] = b
    if b.requester in st.pieces:
        _review(rec, st, b)


@projects(HelpResponse)
def _response(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, HelpResponse)
    if e.source != "coordinator":
        return
    req = st.requests.get(b.request_id)
    _log(rec, e)
    if req is not None and req.requester in st.pieces:
        rec.log(f"puzzle/{req.requester}/review", rr.Clear(recursive=True))


@projects(HelpTimeout)
def _timeout(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, HelpTimeout)
    _log(rec, e)
    req = st.requests.get(b.request_id)
    if req is not None and b.outcome != "rerequest" and req.requester in st.pieces:
        rec.log(f"puzzle/{req.requester}/review", rr.Clear(recursive=True))


@projects(Intervention)
def _intervention(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    # Routed interventions come from the coordinator; map edits stay with it, so those
    # are shown as the supervisor sent them (`log_line` leaves the others out).
    _log(rec, e)


def _log(rec: rr.RecordingStream, e: Envelope) -> None:
    """The event's line of the text log (`viewer.log_lines`), at Rerun's level name."""
    line = log_line(e)
    if line is not None:
        level, text = line
        log_text(rec, text, "WARN" if level == "WARNING" else level)


# ------------------------------------------------------------------ puzzles


@projects(PuzzleTask)
def _task(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, PuzzleTask)
    st.pieces[b.target] = b.pieces
    if b.target not in st.puzzles:
        st.puzzles.append(b.target)
    _log(rec, e)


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
    if b.task == MERGE_APPROVAL:
        where = b.payload.get("location", {})
        mins = [[x * p, y * p] for y, x in where.values()]
        rec.log(f"{base}/pieces", rr.Boxes2D(mins=mins, sizes=[[p, p]] * len(mins),
                                             labels=list(where), colors=[255, 40, 40]))
    elif b.task == TRIM_APPROVAL:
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
    _log(rec, e)
