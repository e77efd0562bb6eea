"""The messages a console page sends over its websocket, and their validation.

Every message is one JSON object with an `op`:

- `{"op": "respond", "request_id": ID, "decision": "approve"|"decline"}`
- `{"op": "respond", "request_id": ID, "decision": "edit", "edit": {"y": Y, "x": X, "turns": T}}`
  (a trim frame; or, for a merge of a single piece, the cell and turns it goes to)
- `{"op": "respond", "request_id": ID, "decision": "edit", "edit": {"x": X, "y": Y, "theta": T}}`
  (a pose in the map frame: metres, radians)
- `{"op": "delete", "target": AGENT, "cluster": C, "pieces": [P, ...]}`
- `{"op": "map_edit", "edit": "cells", "cells": [[ROW, COL], ...], "occupied": BOOL}`
- `{"op": "map_edit", "edit": "line", "r0": R, "c0": C, "r1": R, "c1": C}` (occupied)
- `{"op": "map_edit", "edit": "free_region", "r0": R, "c0": C, "r1": R, "c1": C}`
- `{"op": "mapper", "on": BOOL}` (the headset's map builder)
- `{"op": "walk", "route": [[X, Y], ...]}` (SLAM: where the person carrying the headset
  walks, waypoints in metres; in simulated sessions the world moves the headset along it)
- `{"op": "correct_pose", "x": X, "y": Y, "theta": T}` (SLAM: correct the robot's pose
  unasked, `robot.correct_pose`)
- `{"op": "finish"}` (SLAM: the person has done their part, `slam.finished`)
- `{"op": "availability", "state": "away"|"present"}` (the person steps away or is back:
  `supervisor.availability` from the console, which the coordinator takes as its word)

Anything else raises `ProtocolError` with a reason the page shows as it is.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Literal, cast

MAX_MESSAGE_BYTES = 64 << 10
DECISIONS = ("approve", "decline", "edit")


class ProtocolError(ValueError):
    """A message from the page that is not one of the known actions."""


@dataclass(frozen=True)
class Respond:
    request_id: str
    decision: Literal["approve", "decline", "edit"]
    edit: dict[str, float] | None = None
    """`{y, x, turns}` (integers) for a trim frame, `{x, y, theta}` for a pose."""


@dataclass(frozen=True)
class Delete:
    target: str
    cluster: int
    pieces: tuple[int, ...]


@dataclass(frozen=True)
class MapEdit:
    """One edit of the global map, in (row, col) cells of its grid."""

    edit: Literal["cells", "line", "free_region"]
    cells: tuple[tuple[int, int], ...] = ()
    occupied: bool = True
    r0: int = 0
    c0: int = 0
    r1: int = 0
    c1: int = 0


@dataclass(frozen=True)
class Mapper:
    on: bool


@dataclass(frozen=True)
class Walk:
    route: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class CorrectPoseAction:
    x: float
    y: float
    theta: float


@dataclass(frozen=True)
class Finish:
    pass


@dataclass(frozen=True)
class SetAvailability:
    """The person steps away (`away`) or is back (`present`)."""

    state: Literal["present", "away"]


UiAction = Respond | Delete | MapEdit | Mapper | Walk | CorrectPoseAction | Finish | \
    SetAvailability
AVAILABILITY_STATES = ("away", "present")
MAX_WAYPOINTS = 1000
MAX_CELLS = 4096


def _int(obj: dict[str, Any], key: str, what: str) -> int:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProtocolError(f"{what}: {key!r} must be an integer, not {v!r}")
    return v


def _str(obj: dict[str, Any], key: str, what: str) -> str:
    v = obj.get(key)
    if not isinstance(v, str) or not v or len(v) > 200:
        raise ProtocolError(f"{what}: {key!r} must be a non-empty string")
    return v


def _num(obj: dict[str, Any], key: str, what: str) -> float:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ProtocolError(f"{what}: {key!r} must be a finite number, not {v!r}")
    return float(v)


def _edit(edit: Any) -> dict[str, float]:
    if isinstance(edit, dict) and set(edit) == {"y", "x", "turns"}:
        y, x, turns = (_int(edit, k, "edit") for k in ("y", "x", "turns"))
        if not 0 <= turns <= 3:
            raise ProtocolError(f"edit: turns must be 0..3, not {turns}")
        return {"y": y, "x": x, "turns": turns}
    if isinstance(edit, dict) and set(edit) == {"x", "y", "theta"}:
        px, py, theta = (_num(edit, k, "edit") for k in ("x", "y", "theta"))
        return {"x": px, "y": py, "theta": theta}
    raise ProtocolError("respond: an edit needs 'edit': {y, x, turns} (a trim frame, or a "
                        "merge's single piece) or "
                        "{x, y, theta} (a pose)")


def _map_edit(msg: dict[str, Any]) -> MapEdit:
    kind = msg.get("edit")
    if kind == "cells":
        cells = msg.get("cells")
        if not isinstance(cells, list) or not cells or len(cells) > MAX_CELLS or any(
                not isinstance(c, list) or len(c) != 2
                or any(isinstance(v, bool) or not isinstance(v, int) for v in c)
                for c in cells):
            raise ProtocolError(f"map_edit: 'cells' must be a list of 1..{MAX_CELLS} "
                                "[row, col] integer pairs")
        occupied = msg.get("occupied")
        if not isinstance(occupied, bool):
            raise ProtocolError("map_edit: 'occupied' must be true or false")
        return MapEdit("cells", tuple(sorted({(int(r), int(c)) for r, c in cells})),
                       occupied)
    if kind in ("line", "free_region"):
        r0, c0, r1, c1 = (_int(msg, k, "map_edit") for k in ("r0", "c0", "r1", "c1"))
        if kind == "free_region":  # any two opposite corners
            r0, r1, c0, c1 = min(r0, r1), max(r0, r1), min(c0, c1), max(c0, c1)
        return MapEdit(cast(Literal["line", "free_region"], kind), (), kind == "line",
                       r0, c0, r1, c1)
    raise ProtocolError(f"map_edit: 'edit' must be cells, line or free_region, not {kind!r}")


def parse_message(text: str | bytes) -> UiAction:
    if len(text) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(text)} bytes (at most {MAX_MESSAGE_BYTES})")
    try:
        msg = json.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"not JSON: {exc}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("a message must be a JSON object")
    op = msg.get("op")
    if op == "respond":
        rid = _str(msg, "request_id", "respond")
        decision = msg.get("decision")
        if decision not in DECISIONS:
            raise ProtocolError(f"respond: decision must be one of {', '.join(DECISIONS)}, "
                                f"not {decision!r}")
        if decision != "edit":
            if msg.get("edit") not in (None, {}):
                raise ProtocolError(f"respond: only an edit carries 'edit', not {decision}")
            return Respond(rid, cast(Literal["approve", "decline"], decision))
        return Respond(rid, "edit", _edit(msg.get("edit")))
    if op == "delete":
        target = _str(msg, "target", "delete")
        cluster = _int(msg, "cluster", "delete")
        pieces = msg.get("pieces")
        if not isinstance(pieces, list) or not pieces or len(pieces) > 10_000 or any(
                isinstance(p, bool) or not isinstance(p, int) for p in pieces):
            raise ProtocolError("delete: 'pieces' must be a non-empty list of integers")
        return Delete(target, cluster, tuple(sorted(set(pieces))))
    if op == "map_edit":
        return _map_edit(msg)
    if op == "mapper":
        on = msg.get("on")
        if not isinstance(on, bool):
            raise ProtocolError("mapper: 'on' must be true or false")
        return Mapper(on)
    if op == "walk":
        route = msg.get("route")
        if not isinstance(route, list) or not route or len(route) > MAX_WAYPOINTS or any(
                not isinstance(p, list) or len(p) != 2 for p in route):
            raise ProtocolError(f"walk: 'route' must be a list of 1..{MAX_WAYPOINTS} [x, y] "
                                "waypoints")
        return Walk(tuple((_num({"x": p[0]}, "x", "walk"), _num({"y": p[1]}, "y", "walk"))
                          for p in route))
    if op == "correct_pose":
        if set(msg) != {"op", "x", "y", "theta"}:
            raise ProtocolError("correct_pose needs exactly x, y, theta")
        return CorrectPoseAction(*(_num(msg, k, "correct_pose") for k in ("x", "y", "theta")))
    if op == "finish":
        if set(msg) != {"op"}:
            raise ProtocolError("finish takes nothing but 'op'")
        return Finish()
    if op == "availability":
        if set(msg) != {"op", "state"}:
            raise ProtocolError("availability needs exactly 'state' (away or present)")
        state = msg.get("state")
        if state not in AVAILABILITY_STATES:
            raise ProtocolError(f"availability: 'state' must be away or present, not {state!r}")
        return SetAvailability(cast(Literal["present", "away"], state))
    raise ProtocolError(f"unknown op {op!r} (known: respond, delete, map_edit, mapper, walk, "
                        "correct_pose, finish, availability)")
