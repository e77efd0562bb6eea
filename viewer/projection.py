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
- `slam/world/...`              maps, trajectories, particles, headset and edits, in
                                metres in the map frame (`viewer/slam_projection.py`)
- `slam/n_eff`, ...             N_eff, its threshold and the particles' spread

The application id names the layout (`ViewState.application_id`: `jisa-puzzle`,
`jisa-slam`, `jisa-full`, `jisa-log`), so that the viewer remembers a blueprint per
layout; the recording id is the session id.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import rerun as rr
import rerun.blueprint as rrb

from bus_schema import Envelope
from bus_schema.events import AgentHello, SessionStart
from bus_schema.puzzle import PuzzleTask
from bus_schema.slam import SlamMapDelta, SlamPose, SlamTrajectory, SlamTruth
from viewer import jisa_projection, slam_projection
from viewer.state import PROJECTORS, ViewState

#: Both projector modules register on import, the JISA and puzzle ones first (the SLAM
#: projectors chain after them).
_REGISTERED = (jisa_projection, slam_projection)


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


_SLAM_EVENTS = (SlamMapDelta, SlamPose, SlamTruth, SlamTrajectory)


def note_layout(st: ViewState, e: Envelope) -> None:
    """Fold what one event says about the layout: puzzles, agent kinds, SLAM."""
    b = e.body
    if isinstance(b, PuzzleTask):
        if b.target not in st.puzzles:
            st.puzzles.append(b.target)
    elif isinstance(b, AgentHello):
        st.agents[e.source] = b.agent_kind
    elif isinstance(b, SessionStart):
        kinds = b.config.get("agent_kinds") if isinstance(b.config, dict) else None
        if isinstance(kinds, dict):
            for agent, kind in kinds.items():
                st.agents.setdefault(str(agent), str(kind))
    elif isinstance(b, _SLAM_EVENTS):
        st.slam = True


def layout_of(events: Iterable[Envelope]) -> ViewState:
    """What the blueprint and the application id need to know before projecting:
    which views exist."""
    st = ViewState()
    for e in events:
        note_layout(st, e)
    return st


def project_one(rec: rr.RecordingStream, st: ViewState, e: Envelope, index: int) -> None:
    """Project one event at position `index` of the stream (the `event` timeline)."""
    fn = PROJECTORS.get(type(e.body))
    if fn is None:
        return
    note_layout(st, e)
    rec.set_time("event", sequence=index)
    rec.set_time("sim_time", duration=e.stamp_ns / 1e9)
    fn(rec, st, e)


def project(events: Iterable[Envelope], rec: rr.RecordingStream) -> ViewState:
    st = ViewState()
    for i, e in enumerate(events):
        project_one(rec, st, e, i)
    return st
