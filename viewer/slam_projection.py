"""SLAM entities of the viewer: the robot, headset and fused global maps as separate,
toggleable layers, the human edits, the robot's estimated and true trajectory, the
headset's position, the particles, the final trajectory the robot publishes when it
finishes (its SLAM result), and N_eff against the request threshold.

Maps are drawn as images with north up: pixel (u, v) of a grid with geometry
(x0, y0, delta, rows, cols) is u = (x - x0) / delta, v = rows - (y - y0) / delta, so
poses and edits overlay the map images in one 2D view. Each layer is re-drawn at most
once per simulated second (a session publishes hundreds of deltas).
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
from viewer import jisa_projection
from viewer.state import ViewState, chain, projects

#: The JISA projectors are registered first: the SLAM ones chain after them.
_BEFORE = jisa_projection

REDRAW_NS = 1_000_000_000
TRACK_PIECE = 128
"""Segments per logged piece of a trajectory (see `_extend`)."""


@dataclass
class _Layer:
    geometry: tuple[float, float, float, int, int]
    grid: np.ndarray[Any, Any]
    drawn_ns: int = -(1 << 62)


@dataclass
class _Track:
    points: list[tuple[float, float]] = field(default_factory=list)
    drawn_in: tuple[float, float, float, int, int] | None = None
    """The reference geometry its finished pieces were logged in."""


@dataclass
class SlamView:
    layers: dict[str, _Layer] = field(default_factory=dict)
    track: _Track = field(default_factory=_Track)
    truth: _Track = field(default_factory=_Track)
    geometry: tuple[float, float, float, int, int] | None = None
    """The reference grid (the global map's, else the first seen): pixels of the view."""
    placed: dict[str, tuple[float, float, float, int, int]] = field(default_factory=dict)


def _slam(st: ViewState) -> SlamView:
    view = getattr(st, "_slam", None)
    if view is None:
        view = SlamView()
        st._slam = view  # type: ignore[attr-defined]
    return view


def _pixels(geom: tuple[float, float, float, int, int], xy: np.ndarray[Any, Any]
            ) -> np.ndarray[Any, Any]:
    x0, y0, delta, rows, _ = geom
    xy = np.atleast_2d(np.asarray(xy, np.float64))
    return np.column_stack([(xy[:, 0] - x0) / delta, rows - (xy[:, 1] - y0) / delta])


def _map_image(grid: np.ndarray[Any, Any], draw_order: float) -> Any:
    import cv2

    ok, png = cv2.imencode(".png", np.ascontiguousarray(occupancy_image(grid)[::-1]))
    assert ok
    return rr.EncodedImage(contents=png.tobytes(), media_type="image/png",
                           draw_order=draw_order, opacity=0.6 if draw_order > 1 else 1.0)


def _extend(rec: rr.RecordingStream, entity: str, track: _Track,
            geom: tuple[float, float, float, int, int], color: list[int]) -> None:
    """Log a trajectory whose newest point has just been appended.

    A 2D view shows each entity's latest value, so logging the whole track at every
    pose would cost the session length squared. The track goes out in pieces of
    `TRACK_PIECE` segments instead: each finished piece k once, to `entity/k`, and the
    open one (at most `TRACK_PIECE` points) to `entity`; consecutive pieces share
    their end point, so at any time the view shows the whole track up to then as one
    line. When the reference geometry changes, the finished pieces are logged again in
    its pixels."""
    xy, p = track.points, TRACK_PIECE
    finished = (len(xy) - 1) // p
    if track.drawn_in != geom:
        track.drawn_in, redo = geom, range(finished)
    else:
        redo = range(finished - 1, finished) if finished and (len(xy) - 1) % p == 0 \
            else range(0)
    for k in redo:
        rec.log(f"{entity}/{k}", _strip(geom, xy[k * p:(k + 1) * p + 1], color))
    rec.log(entity, _strip(geom, xy[finished * p:], color))


def _strip(geom: tuple[float, float, float, int, int], xy: list[tuple[float, float]],
           color: list[int]) -> Any:
    return rr.LineStrips2D([_pixels(geom, np.array(xy))], colors=[color])


def _offset(ref: tuple[float, float, float, int, int],
            geom: tuple[float, float, float, int, int]) -> list[float]:
    """Where a layer's top-left pixel lies in the reference layer's pixels (grids of
    different extents share the map frame and the resolution)."""
    x0, y0, delta, rows, _ = ref
    return [(geom[0] - x0) / delta, rows - (geom[1] + geom[3] * geom[2] - y0) / delta, 0.0]


@projects(SlamMapDelta)
def _map_delta(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, SlamMapDelta)
    view = _slam(st)
    geom = (b.x0, b.y0, b.delta, b.rows, b.cols)
    layer = view.layers.get(b.layer)
    if layer is None or layer.geometry != geom:  # a recording may start after the keyframe
        layer = view.layers[b.layer] = _Layer(geom, np.full((b.rows, b.cols), -1, np.int8),
                                              layer.drawn_ns if layer else -(1 << 62))
    layer.grid = b.fold(layer.grid)
    if view.geometry is None or (b.layer == "global" and view.geometry != geom
                                 and "global" not in view.placed):
        view.geometry = geom
    if e.stamp_ns - layer.drawn_ns >= REDRAW_NS or b.keyframe:
        layer.drawn_ns = e.stamp_ns
        if view.placed.get(b.layer) != geom:
            view.placed[b.layer] = geom
            rec.log(f"slam/map/{b.layer}",
                    rr.Transform3D(translation=_offset(view.geometry, geom)))
        order = {"global": 1.0, "robot": 2.0, "headset": 3.0}[b.layer]
        rec.log(f"slam/map/{b.layer}", _map_image(layer.grid, order))


@projects(SlamPose)
def _pose(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, SlamPose)
    view = _slam(st)
    rec.log("slam/n_eff", rr.Scalars(b.n_eff))
    view.track.points.append((b.pose[0], b.pose[1]))
    if view.geometry is None:
        return
    _extend(rec, "slam/robot/trajectory", view.track, view.geometry, [40, 120, 255])
    rec.log("slam/robot/pose", rr.Points2D(_pixels(view.geometry, np.array(b.pose[:2])),
                                           radii=3.0, colors=[[40, 120, 255]],
                                           labels=["robot (estimate)"]))
    sd = float(np.sqrt(max(b.covariance[0, 0], 0) + max(b.covariance[1, 1], 0)))
    rec.log("slam/robot/spread", rr.Scalars(sd))
    if len(b.particles):
        rec.log("slam/robot/particles", rr.Points2D(
            _pixels(view.geometry, b.particles[:, :2]), radii=1.0, colors=[[20, 40, 160]]))


@projects(SlamTrajectory)
def _result(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    """The robot's SLAM result when it finishes: the best particle's own path."""
    b = e.body
    assert isinstance(b, SlamTrajectory)
    view = _slam(st)
    if view.geometry is None or not len(b.poses):
        return
    rec.log("slam/robot/result", rr.LineStrips2D([_pixels(view.geometry, b.poses[:, :2])],
                                                 colors=[[200, 0, 200]],
                                                 labels=["SLAM result (final trajectory)"]))


@projects(SlamTruth)
def _truth(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    assert isinstance(b, SlamTruth)
    view = _slam(st)
    view.truth.points.append((b.robot[0], b.robot[1]))
    if view.geometry is None:
        return
    _extend(rec, "slam/truth/trajectory", view.truth, view.geometry, [60, 200, 60])
    hp = _pixels(view.geometry, np.array([b.headset[:2]]))
    rec.log("slam/headset", rr.Points2D(hp, radii=3.0, colors=[[255, 160, 0]],
                                        labels=["headset"]))


def _n_eff_threshold(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    b = e.body
    if isinstance(b, HelpRequest) and b.task == "pose_estimation" and e.source != "coordinator":
        rec.log("slam/n_eff_threshold", rr.Scalars(b.sc_threshold))


def _edit(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
    """A map edit as the coordinator applies it: the cells `edit_cells` rasterises
    (nothing for an edit it rejects as outside the map); a freed region as its box."""
    b = e.body
    if not isinstance(b, Intervention) or not (e.source == "coordinator"
                                                or b.target == "coordinator"):
        return
    view = _slam(st)
    body = b.body
    if view.geometry is None or not isinstance(body, SetCells | DrawLine | FreeRegion):
        return
    rows, cols = view.geometry[3], view.geometry[4]
    cells = edit_cells(body, rows, cols)
    if isinstance(cells, str):
        return
    if isinstance(body, FreeRegion):
        rec.log(f"slam/edits/{b.intervention_id}", rr.Boxes2D(
            mins=[[body.c0, rows - body.r1 - 1]], sizes=[[body.c1 - body.c0 + 1,
                                                          body.r1 - body.r0 + 1]],
            colors=[[255, 0, 255]], labels=["freed"]))
        return
    r, c = np.divmod(cells[0], cols)
    px = np.column_stack([c + 0.5, rows - r - 0.5])
    rec.log(f"slam/edits/{b.intervention_id}", rr.Points2D(px, radii=0.6,
                                                            colors=[[255, 0, 255]]))


chain(HelpRequest, _n_eff_threshold)
chain(Intervention, _edit)


def views(state: ViewState) -> list[Any]:
    if not any(k in ("robot", "arhmd", "world") for k in state.agents.values()):
        return []
    return [rrb.Vertical(
        rrb.Spatial2DView(name="maps (global, robot, headset), trajectories, edits",
                          origin="slam", contents=["slam/map/**", "slam/robot/**",
                                                   "slam/truth/**", "slam/headset/**",
                                                   "slam/edits/**"]),
        rrb.TimeSeriesView(name="N_eff and threshold", origin="slam",
                           contents=["slam/n_eff", "slam/n_eff_threshold"]),
    )]
