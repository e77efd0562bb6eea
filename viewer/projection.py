"""The viewer as a projection of the event stream onto Rerun (agents never call Rerun).

Each event kind that has something to show has a projector: a function of the event and
the fold state that logs entities. Two timelines: `sim_time` (the envelope's logical
time) and `event` (position in the recording). Entity layout:

- `log`                         text log of requests, responses, time-outs,
                                interventions, errors, gaps and lifecycle, with levels
- `puzzle/<agent>/assembly`     the largest cluster over time (image)
- `puzzle/<agent>/completion`   the largest cluster's share of the pieces (scalar)
- `puzzle/<agent>/review`       the temporary merge under review, the two responsible
                                pieces boxed (`review/pieces`), or the trim frame
                                over the assembly (`review/frame`)
- `puzzle/<agent>/solved`       the final solution
- `slam/...`                    maps, trajectory, particles and N_eff (SLAM sessions)
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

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


@dataclass
class ViewState:
    """What the projection remembers between events (the fold)."""

    pieces: dict[str, np.ndarray[Any, Any]] = field(default_factory=dict)
    requests: dict[str, HelpRequest] = field(default_factory=dict)
    puzzles: list[str] = field(default_factory=list)
    agents: dict[str, str] = field(default_factory=dict)


Projector = Callable[[rr.RecordingStream, ViewState, Envelope], None]
PROJECTORS: dict[type, Projector] = {}


def projects(*kinds: type) -> Callable[[Projector], Projector]:
    def wrap(fn: Projector) -> Projector:
        for k in kinds:
            PROJECTORS[k] = fn
        return fn

    return wrap


def _text(rec: rr.RecordingStream, text: str, level: str = "INFO") -> None:
    rec.log("log", rr.TextLog(text, level=level))


# ------------------------------------------------------------------ lifecycle and JISA


@projects(AgentHello, AgentBye, AgentLost, SessionStart, SessionEnd, Gap, Error)
def _lifecycle(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    if isinstance(b, AgentHello):
        st.agents[e.source] = b.agent_kind
        _text(rec, f"{e.source} ({b.agent_kind}) joined, seed {b.seed}", "DEBUG")
    elif isinstance(b, AgentBye):
        _text(rec, f"{e.source} left: {b.reason}", "DEBUG")
    elif isinstance(b, AgentLost):
        _text(rec, f"{b.agent_id} vanished without agent.bye (last seq {b.last_seq})", "ERROR")
    elif isinstance(b, SessionStart):
        _text(rec, f"session {e.session} started: {b.scenario}, seed {b.seed}, agents "
                   f"{', '.join(b.agents)}")
    elif isinstance(b, SessionEnd):
        _text(rec, f"session ended: {b.reason}", "INFO" if b.ok else "ERROR")
    elif isinstance(b, Gap):
        _text(rec, f"gap: {b.gap_source} events {b.first_missing}..{b.last_missing} never "
                   "arrived", "WARN")
    elif isinstance(b, Error):
        _text(rec, f"{e.source} rejected an input ({b.stage}): {b.reason}", "ERROR")


@projects(HelpRequest)
def _request(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, HelpRequest)
    if e.source == "coordinator":
        # Offered by reference (no payload or arrays): the review below is drawn from the
        # agent's own request, which may come before or after this in recording order.
        _text(rec, f"offered to the supervisor: {b.request_id} ({b.task})", "DEBUG")
        return
    st.requests[b.request_id] = b
    _text(rec, f"{b.requester} asks for help: {b.task} [{b.request_id}], {b.sc_metric} "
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
    _text(rec, f"{b.responder} answered {b.request_id}: {b.decision}"
               + (f" {b.edit}" if b.edit else ""))
    if req is not None and req.requester in st.pieces:
        rec.log(f"puzzle/{req.requester}/review", rr.Clear(recursive=True))


@projects(HelpTimeout)
def _timeout(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, HelpTimeout)
    _text(rec, f"no response to {b.request_id}: {b.strategy} -> {b.outcome}", "WARN")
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
        _text(rec, f"intervention {b.intervention_id} by {b.responder or e.source} on {b.target}: "
                   f"{type(b.body).TYPE} {_describe(b.body)}")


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
    _text(rec, f"{b.target} got a puzzle: {b.name}, {b.rows}x{b.cols} pieces of "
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
    rec.log(f"puzzle/{e.source}/assembly", _image(tile_layout(pieces, main)))


def _review(rec: rr.RecordingStream, st: ViewState, b: HelpRequest) -> None:
    pieces = st.pieces[b.requester]
    layout = b.arrays.get("layout")
    if layout is None:
        return
    layout = layout.astype(np.int64)
    p = pieces.shape[1]
    base = f"puzzle/{b.requester}/review"
    rec.log(base, _image(tile_layout(pieces, layout)))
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
            _image(tile_layout(pieces, solution_layout(b.grid, b.turns))))
    _text(rec, f"{e.source} solved its puzzle: {b.merges} merges, {b.requests} requests")


# ------------------------------------------------------------------ driving


def blueprint(st: ViewState) -> rrb.Blueprint:
    views: list[Any] = []
    for agent in st.puzzles:
        views.append(rrb.Vertical(
            rrb.Spatial2DView(name=f"{agent} assembly", origin=f"puzzle/{agent}/assembly"),
            rrb.Spatial2DView(name=f"{agent} under review", origin=f"puzzle/{agent}/review"),
            rrb.TimeSeriesView(name=f"{agent} completion", origin=f"puzzle/{agent}/completion"),
        ))

    views += slam_projection.views(st)
    views.append(rrb.TextLogView(name="requests, interventions, errors", origin="log"))
    return rrb.Blueprint(rrb.Horizontal(*views), collapse_panels=True)


def layout_of(events: Iterable[Envelope]) -> ViewState:
    """What the blueprint needs to know before projecting: which views exist."""
    st = ViewState()
    for e in events:
        if isinstance(e.body, PuzzleTask) and e.body.target not in st.puzzles:
            st.puzzles.append(e.body.target)
        elif isinstance(e.body, AgentHello):
            st.agents[e.source] = e.body.agent_kind
    return st


def _image(img: np.ndarray[Any, Any]) -> Any:
    """Photographs go in as JPEG: a session logs hundreds of cluster images."""
    return rr.Image(img).compress(jpeg_quality=85)


def project_one(rec: rr.RecordingStream, st: ViewState, e: Envelope, index: int) -> None:
    """Project one event at position `index` of the stream (the `event` timeline)."""
    fn = PROJECTORS.get(type(e.body))
    if fn is None:
        return
    if isinstance(e.body, PuzzleTask) and e.body.target not in st.puzzles:
        st.puzzles.append(e.body.target)
    rec.set_time("event", sequence=index)
    rec.set_time("sim_time", duration=e.stamp_ns / 1e9)
    fn(rec, st, e)


def project(events: Iterable[Envelope], rec: rr.RecordingStream) -> ViewState:
    st = ViewState()
    for i, e in enumerate(events):
        project_one(rec, st, e, i)
    return st


from . import slam_projection  # noqa: E402 - registers the SLAM projectors
