"""The SLAM part of the console: the global map (folded from the coordinator's deltas),
the robot's latest estimate and its particles, where the robot and the headset really
are, and what the person did to them (map edits, the headset's map builder, a walk,
pose corrections, "done").

Pure like the reducer that holds it (`reducer.py`): `fold` takes one SLAM event into the
view and says what the log should say; each of the person's SLAM actions is checked
against the view (the map's geometry, the coordinator's own rasterisation of edits,
`agents.grid.edits.edit_cells`) and answers with what to send or why not. The log, the
revision and the intervention ids stay with the reducer, which is common to every
application.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.grid.deltas import apply_delta
from agents.grid.edits import edit_cells
from bus_schema import Envelope, key_expr
from bus_schema.events import COORDINATOR
from bus_schema.interventions import (
    CorrectPose,
    DrawLine,
    FreeRegion,
    HeadsetMapper,
    SetCells,
)
from bus_schema.slam import SlamFinished, SlamMapDelta, SlamPose, SlamTruth, SlamWalk

from .protocol import CorrectPoseAction, MapEdit, Mapper, Walk

EVENTS = (SlamMapDelta, SlamPose, SlamTruth, SlamFinished)
"""The events `fold` takes."""
EDITS_SHOWN = 200
HEADSET_KIND = "arhmd"
PARTICLES_SHOWN = 500
"""At most this many of the robot's particles go to the page (evenly picked)."""


@dataclass(frozen=True)
class MapGeometry:
    x0: float
    y0: float
    delta: float
    rows: int
    cols: int

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x < self.x0 + self.cols * self.delta and \
            self.y0 <= y < self.y0 + self.rows * self.delta


@dataclass
class SlamView:
    """The SLAM part of what the console has seen: the global map (from the
    coordinator's deltas), the robot's latest estimate, where the headset is, and the
    map edits this console made (drawn as a layer)."""

    geometry: MapGeometry | None = None
    grid: np.ndarray[Any, Any] | None = None
    map_seq: int = -1
    robot: str = ""
    pose: dict[str, Any] | None = None
    headset: tuple[float, float, float] | None = None
    seen_robot: tuple[float, float, float] | None = None
    """Where the robot really is (`slam.truth`): what a person in the room sees."""
    edits: list[dict[str, Any]] = field(default_factory=list)
    mapper_on: bool | None = None
    finished: bool = False
    """The person said their part is done (`slam.finished`)."""
    walk: list[list[float]] = field(default_factory=list)
    """The last route this console sent (`slam.walk`)."""


def subscriptions(session: str) -> tuple[str, ...]:
    """The coordinator's global map, and every agent's pose, truth and "finished"."""
    return (
        key_expr(session, COORDINATOR, SlamMapDelta.STREAM),
        key_expr(session, "*", SlamPose.STREAM),
        key_expr(session, "*", SlamTruth.STREAM),
        key_expr(session, "*", SlamFinished.STREAM),
    )


def _particles(p: np.ndarray[Any, Any]) -> list[list[float]]:
    """The particles for the page: [x, y] to the millimetre and theta to 0.01 rad."""
    arr = np.asarray(p, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or not len(arr):
        return []
    if len(arr) > PARTICLES_SHOWN:
        arr = arr[np.linspace(0, len(arr) - 1, PARTICLES_SHOWN).astype(np.int64)]
    out = np.round(arr, 3)
    out[:, 2] = np.round(arr[:, 2], 2)
    return out.tolist()  # type: ignore[no-any-return]


def fold(sv: SlamView, env: Envelope) -> tuple[str, str] | None:
    """One of `EVENTS` into `sv`; the (level, text) line for the log, if it calls for
    one."""
    b = env.body
    if isinstance(b, SlamMapDelta):
        if b.layer != "global" or env.source != COORDINATOR:
            return None
        try:
            grid = apply_delta(sv.grid, b.keyframe, b.rows, b.cols, b.index, b.values)
        except ValueError as exc:
            return "error", f"global map delta {b.seq}: {exc}"
        sv.grid, sv.map_seq = grid, b.seq
        sv.geometry = MapGeometry(b.x0, b.y0, b.delta, b.rows, b.cols)
    elif isinstance(b, SlamPose):
        sv.robot = env.source
        cov = np.asarray(b.covariance, dtype=np.float64)
        sv.pose = {"scan": b.scan, "pose": [round(float(v), 4) for v in b.pose],
                   "mean": [round(float(v), 4) for v in b.mean],
                   "cov_xy": [round(float(v), 6) for v in
                              (cov[0, 0], cov[0, 1], cov[1, 1])]
                   if cov.shape[0] >= 2 and cov.shape[1] >= 2 else [0.0, 0.0, 0.0],
                   "n_eff": round(b.n_eff, 3), "corrected": b.corrected,
                   "particles": _particles(b.particles),
                   "t": round(env.stamp_ns / 1e9, 2)}
        if b.corrected:
            return "info", f"{env.source} pose corrected: " \
                f"({b.pose[0]:.2f}, {b.pose[1]:.2f}, {math.degrees(b.pose[2]):.0f} deg)"
    elif isinstance(b, SlamTruth):
        sv.headset = tuple(round(float(v), 4) for v in b.headset)  # type: ignore[assignment]
        sv.seen_robot = tuple(round(float(v), 4) for v in b.robot)  # type: ignore[assignment]
    elif isinstance(b, SlamFinished):
        return "info", f"{env.source} finished: {b.reached} goals " \
            f"reached, {b.unreachable} unreachable{' ' + b.detail if b.detail else ''}"
    return None


# ------------------------------------------------------------ what the person does

def pose_edit_error(sv: SlamView, task: str, edit: dict[str, float]) -> str | None:
    """Why the edit of a pose request (one of `bus_schema.tasks.POSE_TASKS`) cannot be sent, if it
    cannot: it is a pose, and on the map once there is one."""
    if "theta" not in edit:
        return f"a {task} edit is a pose {{x, y, theta}}, not {edit}"
    g = sv.geometry
    if g is not None and not g.contains(edit["x"], edit["y"]):
        return f"the pose ({edit['x']:.2f}, {edit['y']:.2f}) is off the map " \
            f"(x {g.x0:.2f}..{g.x0 + g.cols * g.delta:.2f}, y {g.y0:.2f}.." \
            f"{g.y0 + g.rows * g.delta:.2f}): nothing sent"
    return None


def rounded_pose(edit: dict[str, float]) -> dict[str, float]:
    """A pose edit as it is sent: x, y to 0.1 mm and the heading in (-pi, pi]."""
    return {"x": round(edit["x"], 4), "y": round(edit["y"], 4),
            "theta": round(math.remainder(edit["theta"], 2 * math.pi), 5)}


def map_edit(sv: SlamView, a: MapEdit
             ) -> tuple[str, SetCells | DrawLine | FreeRegion, str] | str:
    """The person's edit of the global map: (target, intervention body, what the log
    says), or why it cannot be sent. Once sent, `remember_edit` draws it."""
    g = sv.geometry
    if g is None:
        return "no global map yet: nothing to edit"
    body: SetCells | DrawLine | FreeRegion
    if a.edit == "cells":
        body = SetCells(np.array(a.cells, dtype=np.int32).reshape(-1, 2), a.occupied)
        what = f"{len(a.cells)} cell{'s' * (len(a.cells) != 1)} " \
            f"{'occupied' if a.occupied else 'free'}"
    elif a.edit == "line":
        body = DrawLine(a.r0, a.c0, a.r1, a.c1)
        what = f"line of occupied cells ({a.r0}, {a.c0}) to ({a.r1}, {a.c1})"
    else:
        body = FreeRegion(a.r0, a.c0, a.r1, a.c1)
        what = f"free rows {a.r0}..{a.r1}, cols {a.c0}..{a.c1}"
    cells = edit_cells(body, g.rows, g.cols)
    if isinstance(cells, str):
        return f"map edit not sent: {cells}"
    return COORDINATOR, body, what


def remember_edit(sv: SlamView, intervention_id: str, a: MapEdit) -> None:
    """A sent map edit in the page's layer of this console's edits (the last
    `EDITS_SHOWN`)."""
    shown: dict[str, Any] = {"id": intervention_id, "edit": a.edit}
    if a.edit == "cells":
        shown.update(cells=[list(c) for c in a.cells], occupied=a.occupied)
    else:
        shown.update(r0=a.r0, c0=a.c0, r1=a.r1, c1=a.c1)
    sv.edits.append(shown)
    del sv.edits[:-EDITS_SHOWN]


def mapper(sv: SlamView, kinds: Mapping[str, str], a: Mapper
           ) -> tuple[str, HeadsetMapper, str] | str:
    """The headset's map builder on or off: (target, body, what the log says), or why
    not. `kinds` is each known agent's kind; the first headset by id gets it."""
    headsets = sorted(k for k, kind in kinds.items() if kind == HEADSET_KIND)
    if not headsets:
        return "no headset in this session: nothing sent"
    sv.mapper_on = a.on
    return headsets[0], HeadsetMapper(a.on), \
        f"{headsets[0]} map builder {'on' if a.on else 'off'}"


def correct(sv: SlamView, a: CorrectPoseAction) -> tuple[str, CorrectPose, str] | str:
    """The robot's pose corrected unasked: (target, body, what the log says), or why
    not (no estimate or map yet, off the map)."""
    g = sv.geometry
    if not sv.robot or g is None:
        return "no robot estimate and map yet: nothing to correct"
    if not g.contains(a.x, a.y):
        return f"the pose ({a.x:.2f}, {a.y:.2f}) is off the map: nothing sent"
    body = CorrectPose(round(a.x, 4), round(a.y, 4),
                       round(math.remainder(a.theta, 2 * math.pi), 5))
    return sv.robot, body, f"{sv.robot} pose corrected unasked " \
        f"to ({body.x:.2f}, {body.y:.2f}, {math.degrees(body.theta):.0f} deg)"


def walk(sv: SlamView, a: Walk) -> tuple[SlamWalk, str] | str:
    """The person's route on the map (kept to draw): the `slam.walk` to send and what the
    log says, or why not."""
    g = sv.geometry
    if g is None:
        return "no global map yet: nowhere to walk"
    off = [p for p in a.route if not g.contains(*p)]
    if off:
        return f"waypoint ({off[0][0]:.2f}, {off[0][1]:.2f}) is off the map: nothing sent"
    sv.walk = [[round(x, 3), round(y, 3)] for x, y in a.route]
    return SlamWalk(np.asarray(sv.walk, dtype=np.float64)), \
        f"walk: {len(a.route)} waypoint{'s' * (len(a.route) != 1)} to " \
        f"({a.route[-1][0]:.2f}, {a.route[-1][1]:.2f})"


def finish(sv: SlamView, agent_id: str) -> tuple[SlamFinished, str] | str:
    """The person's part is done, said once: the `slam.finished` to send and what the
    log says, or why not."""
    if sv.geometry is None and sv.pose is None:
        return "no SLAM session here: nothing to finish"
    if sv.finished:
        return "you already said you are done: nothing sent"
    sv.finished = True
    return SlamFinished(detail=f"{agent_id}: the person at the console is done"), \
        "done: slam.finished"
