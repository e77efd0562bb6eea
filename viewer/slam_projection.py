"""SLAM entities of the viewer: the robot, headset and fused global maps as separate,
toggleable layers, the human edits, the robot's estimated and true trajectory, the
headset's position, the particles, the final trajectory the robot publishes when it
finishes (its SLAM result), and N_eff against the request threshold.

Everything spatial is logged in metres, in the map frame, under `slam/world`:

- A grid with geometry (x0, y0, delta, rows, cols) is an image whose rows are the
  grid's rows as recorded (row 0 is the southern edge, y0), placed by a transform on
  its entity with scale `delta` and translation (x0, y0): image pixel (u, v) spans
  [x0 + u * delta, x0 + (u + 1) * delta] x [y0 + v * delta, y0 + (v + 1) * delta], so
  cell (row, col) is centred at (x0 + (col + 0.5) * delta, y0 + (row + 0.5) * delta).
- Poses, trajectories, particles, the truth, the headset and the edits are points and
  lines in metres.
- A 2D view draws its y axis downwards; `slam/world` mirrors y once (scale (1, -1, 1))
  so that north (+y) is up on screen, for the maps and the poses alike.

Each layer is re-drawn at most once per simulated second (a session publishes hundreds
of deltas).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from agents.grid.edits import edit_cells
from agents.grid.render import occupancy_image
from bus_schema import Envelope
from bus_schema.events import HelpRequest, Intervention
from bus_schema.interventions import DrawLine, FreeRegion, SetCells
from bus_schema.slam import SlamMapDelta, SlamPose, SlamTrajectory, SlamTruth
from bus_schema.tasks import POSE_ESTIMATION
from viewer import jisa_projection
from viewer.state import ViewState, chain, projects

#: The JISA projectors are registered first: the SLAM ones chain after them.
_BEFORE = jisa_projection

WORLD = "slam/world"
"""The map frame (metres, y north); every spatial SLAM entity is under it."""
NORTH_UP = (1.0, -1.0, 1.0)
"""The scale of `WORLD` in the view's frame: a 2D view's y points down."""
REDRAW_NS = 1_000_000_000
TRACK_PIECE = 128
"""Segments per logged piece of a trajectory (see `_extend`)."""
LINE = rr.Radius.ui_points(1.5)

Geometry = tuple[float, float, float, int, int]
"""(x0, y0, delta, rows, cols) of a grid."""


@dataclass
class _Layer:
    geometry: Geometry
    grid: np.ndarray[Any, Any]
    drawn_ns: int = -(1 << 62)


@dataclass
class _Track:
    points: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class SlamView:
    layers: dict[str, _Layer] = field(default_factory=dict)
    track: _Track = field(default_factory=_Track)
    truth: _Track = field(default_factory=_Track)
    geometry: Geometry | None = None
    """The grid the supervisor's edits index (the global map's, else the first seen)."""
    placed: dict[str, Geometry] = field(default_factory=dict)
    """The geometry each layer's transform was logged with."""


def _slam(rec: rr.RecordingStream, st: ViewState) -> SlamView:
    view = getattr(st, "_slam", None)
    if view is None:
        view = SlamView()
        st._slam = view  # type: ignore[attr-defined]
        st.slam = True
        rec.log(WORLD, rr.Transform3D(scale=NORTH_UP), static=True)
    return view


def cell_centres(geom: Geometry, rows: np.ndarray[Any, Any], cols: np.ndarray[Any, Any]
                 ) -> np.ndarray[Any, Any]:
    """Where cells (row, col) of a grid are centred, in metres."""
    x0, y0, delta, _, _ = geom
    return np.column_stack([x0 + (np.asarray(cols, np.float64) + 0.5) * delta,
                            y0 + (np.asarray(rows, np.float64) + 0.5) * delta])


def _xy(pose: Any) -> np.ndarray[Any, Any]:
    """A pose's position as one 2D point (metres)."""
    return np.asarray(pose, np.float64).reshape(1, -1)[:, :2]


def _placement(geom: Geometry) -> Any:
    """The transform that puts a grid's image (pixel = cell) in the map frame."""
    x0, y0, delta, _, _ = geom
    return rr.Transform3D(translation=[x0, y0, 0.0], scale=[delta, delta, 1.0])


def _map_image(grid: np.ndarray[Any, Any], draw_order: float) -> Any:
    import cv2

    # rows as recorded: the placement and `NORTH_UP` put row 0 at the bottom
    ok, png = cv2.imencode(".png", np.ascontiguousarray(occupancy_image(grid)))
    assert ok
    return rr.EncodedImage(contents=png.tobytes(), media_type="image/png",
                           draw_order=draw_order, opacity=0.6 if draw_order > 1 else 1.0)


def _extend(rec: rr.RecordingStream, entity: str, track: _Track, color: list[int]) -> None:
    """Log a trajectory whose newest point has just been appended.

    A 2D view shows each entity's latest value, so logging the whole track at every
    pose would cost the session length squared. The track goes out in pieces of
    `TRACK_PIECE` segments instead: each finished piece k once, to `entity/k`, and the
    open one (at most `TRACK_PIECE` points) to `entity`; consecutive pieces share
    their end point, so at any time the view shows the whole track up to then as one
    line."""
    xy, p = track.points, TRACK_PIECE
    finished = (len(xy) - 1) // p
    if finished and (len(xy) - 1) % p == 0:
        k = finished - 1
        rec.log(f"{entity}/{k}", _strip(xy[k * p:(k + 1) * p + 1], color))
    rec.log(entity, _strip(xy[finished * p:], color))


def _strip(xy: list[tuple[float, float]], color: list[int]) -> Any:
    return rr.LineStrips2D([np.array(xy, np.float64)], colors=[color], radii=LINE)


@projects(SlamMapDelta)
def _map_delta(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, SlamMapDelta)
    view = _slam(rec, st)
    geom = b.geometry
    layer = view.layers.get(b.layer)
    grid = b.fold_layer((layer.grid, layer.geometry) if layer else None)
    if layer is None or layer.geometry != geom:
        layer = view.layers[b.layer] = _Layer(geom, grid,
                                              layer.drawn_ns if layer else -(1 << 62))
    layer.grid = grid
    if view.geometry is None or (b.layer == "global" and view.geometry != geom):
        view.geometry = geom
    if e.stamp_ns - layer.drawn_ns >= REDRAW_NS or b.keyframe:
        layer.drawn_ns = e.stamp_ns
        path = f"{WORLD}/map/{b.layer}"
        if view.placed.get(b.layer) != geom:
            view.placed[b.layer] = geom
            rec.log(path, _placement(geom))
        order = {"global": 1.0, "robot": 2.0, "headset": 3.0}[b.layer]
        rec.log(path, _map_image(layer.grid, order))


@projects(SlamPose)
def _pose(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, SlamPose)
    view = _slam(rec, st)
    rec.log("slam/n_eff", rr.Scalars(b.n_eff))
    view.track.points.append((float(b.pose[0]), float(b.pose[1])))
    _extend(rec, f"{WORLD}/robot/trajectory", view.track, [40, 120, 255])
    rec.log(f"{WORLD}/robot/pose", rr.Points2D(_xy(b.pose), radii=rr.Radius.ui_points(5.0),
                                               colors=[[40, 120, 255]],
                                               labels=["robot (estimate)"]))
    sd = float(np.sqrt(max(b.covariance[0, 0], 0) + max(b.covariance[1, 1], 0)))
    rec.log("slam/robot/spread", rr.Scalars(sd))
    if len(b.particles):
        rec.log(f"{WORLD}/robot/particles", rr.Points2D(
            b.particles[:, :2], radii=rr.Radius.ui_points(1.5), colors=[[20, 40, 160]]))


@projects(SlamTrajectory)
def _result(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    """The robot's SLAM result when it finishes: the best particle's own path."""
    b = e.body
    assert isinstance(b, SlamTrajectory)
    _slam(rec, st)
    if not len(b.poses):
        return
    rec.log(f"{WORLD}/robot/result", rr.LineStrips2D(
        [b.poses[:, :2]], colors=[[200, 0, 200]], radii=LINE,
        labels=["SLAM result (final trajectory)"]))


@projects(SlamTruth)
def _truth(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, SlamTruth)
    view = _slam(rec, st)
    view.truth.points.append((float(b.robot[0]), float(b.robot[1])))
    _extend(rec, f"{WORLD}/truth/trajectory", view.truth, [60, 200, 60])
    rec.log(f"{WORLD}/headset", rr.Points2D(_xy(b.headset), radii=rr.Radius.ui_points(5.0),
                                            colors=[[255, 160, 0]], labels=["headset"]))


def _n_eff_threshold(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    if isinstance(b, HelpRequest) and b.task == POSE_ESTIMATION and e.source != "coordinator":
        rec.log("slam/n_eff_threshold", rr.Scalars(b.sc_threshold))


def _edit(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    """A map edit as the coordinator applies it: the cells `edit_cells` rasterises
    (nothing for an edit it rejects as outside the map), at their centres; a freed
    region as its box."""
    b = e.body
    if not isinstance(b, Intervention) or not (e.source == "coordinator"
                                                or b.target == "coordinator"):
        return
    body = b.body
    if not isinstance(body, SetCells | DrawLine | FreeRegion):
        return
    geom = _slam(rec, st).geometry
    if geom is None:
        return
    x0, y0, delta, rows, cols = geom
    cells = edit_cells(body, rows, cols)
    if isinstance(cells, str):
        return
    path = f"{WORLD}/edits/{b.intervention_id}"
    if isinstance(body, FreeRegion):
        rec.log(path, rr.Boxes2D(
            mins=[[x0 + body.c0 * delta, y0 + body.r0 * delta]],
            sizes=[[(body.c1 - body.c0 + 1) * delta, (body.r1 - body.r0 + 1) * delta]],
            colors=[[255, 0, 255]], radii=LINE, labels=["freed"]))
        return
    r, c = np.divmod(cells[0], cols)
    rec.log(path, rr.Points2D(cell_centres(geom, r, c), radii=0.6 * delta,
                              colors=[[255, 0, 255]]))


chain(HelpRequest, _n_eff_threshold)
chain(Intervention, _edit)


def views(state: ViewState) -> list[Any]:
    if not state.has_slam():
        return []
    return [rrb.Vertical(
        # origin `slam`, not `slam/world`: the view's frame is its origin's, and the
        # mirror on `slam/world` is what puts north up
        rrb.Spatial2DView(name="maps (global, robot, headset), trajectories, edits (m)",
                          origin="slam", contents=[f"{WORLD}/**"]),
        rrb.TimeSeriesView(name="N_eff and threshold", origin="slam",
                           contents=["slam/n_eff", "slam/n_eff_threshold"]),
    )]
