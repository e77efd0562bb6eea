"""What the page shows, as JSON: built on the shell thread from the reducer state.
Images are PNGs kept in a small cache under content keys; the page fetches a key only
when it changes, so a snapshot stays small. The global map is not in the snapshot: it
goes to the page as binary keyframes and deltas of changed cells (`map_keyframe`,
`map_delta`), which the page paints into an offscreen image cell by cell."""

from __future__ import annotations

import struct
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from agents.puzzle.render import render_layout
from bus_schema.tasks import MERGE_APPROVAL

from .puzzle_view import PuzzleView, single_part
from .reducer import ConsoleState, Offered, Presence, Served
from .slam_view import SlamView

CACHE_SIZE = 64
SILENT_NS = 3_000_000_000
"""An agent that has sent nothing for this long (wall time) is shown as silent."""
MAP_KEYFRAME, MAP_DELTA = 1, 2
_HEADER = struct.Struct("<B3xIIiI")


def map_keyframe(grid: np.ndarray[Any, Any], seq: int) -> bytes:
    """A binary websocket message with the whole grid: a 20-byte header (type 1, rows,
    cols, map seq, cell count) and one int8 per cell, row-major."""
    rows, cols = grid.shape
    return _HEADER.pack(MAP_KEYFRAME, rows, cols, seq, rows * cols) + \
        np.ascontiguousarray(grid, dtype=np.int8).tobytes()


def map_delta(grid: np.ndarray[Any, Any], index: np.ndarray[Any, Any], seq: int) -> bytes:
    """A binary websocket message with changed cells: the header (type 2, ..., n), n
    int32 flat indices (row * cols + col), then n int8 values."""
    rows, cols = grid.shape
    values: bytes = grid.reshape(-1)[index].astype(np.int8).tobytes()
    return _HEADER.pack(MAP_DELTA, rows, cols, seq, index.size) + \
        index.astype("<i4").tobytes() + values


class ImageCache:
    def __init__(self) -> None:
        self._png: OrderedDict[str, bytes] = OrderedDict()

    def put(self, key: str, rgb: Callable[[], np.ndarray[Any, Any]]) -> str:
        """The key of the image ``rgb()`` renders; rendered and encoded only when the
        key is new (a snapshot is built every push, the image changes far less)."""
        if key not in self._png:
            ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb()),
                                                        cv2.COLOR_RGB2BGR))
            assert ok
            self._png[key] = buf.tobytes()
            while len(self._png) > CACHE_SIZE:
                self._png.popitem(last=False)
        return key

    def get(self, key: str) -> bytes | None:
        return self._png.get(key)


def _cells(layout: np.ndarray[Any, Any]) -> list[list[int]]:
    """(piece, y, x) of the rows of one cluster, shifted so the top-left is (0, 0)."""
    ys, xs = layout[:, -3], layout[:, -2]
    return [[int(p), int(y), int(x)] for p, y, x in
            zip(layout[:, -4].tolist(), (ys - ys.min()).tolist(), (xs - xs.min()).tolist(),
                strict=True)]


def _request(o: Offered, now_ns: int, images: ImageCache, answered: str | None
             ) -> dict[str, Any]:
    r = o.request
    out: dict[str, Any] = {
        "request_id": r.request_id, "requester": r.requester, "task": r.task,
        "sc_value": r.sc_value, "sc_threshold": r.sc_threshold, "blocking": r.blocking,
        "strategy": r.no_response_strategy, "default": r.default_decision,
        "remaining_s": None if o.deadline_ns < 0 else round(max(o.deadline_ns - now_ns, 0)
                                                           / 1e9, 1),
        "payload": r.payload, "answered": answered,
    }
    image, layout = r.arrays.get("image"), r.arrays.get("layout")
    if image is not None:
        out["image"] = images.put(f"req-{r.request_id}", lambda: image)
    if layout is not None and len(layout):
        ys, xs = layout[:, -3], layout[:, -2]
        out["grid"] = [int(ys.max()) + 1, int(xs.max()) + 1]
        side = single_part(r) if r.task == MERGE_APPROVAL else None
        if side is not None:
            # The piece the merge moves and its proposed cell: the person may answer
            # with another cell for it (an `edit`).
            p, y, x, t = (int(v) for v in layout[np.asarray(r.arrays["part"]) == side][0, :4])
            out["single"] = {"piece": p, "y": y, "x": x, "turns": t}
    return out


def _priority(o: Offered) -> tuple[int, int, str, str]:
    """The coordinator's order: blocking first, then arrival, requester, id."""
    r = o.request
    return (0 if r.blocking else 1, o.arrived_ns, r.requester, r.request_id)


def _puzzle(v: PuzzleView, images: ImageCache) -> dict[str, Any]:
    out: dict[str, Any] = {"target": v.target, "name": v.name, "phase": v.phase,
                           "merges": v.merges, "completion": round(v.completion, 4),
                           "rows": v.rows, "cols": v.cols, "piece_px": int(v.pieces.shape[1])}
    if v.layout is not None and len(v.layout):
        ids, counts = np.unique(v.layout[:, 0], return_counts=True)
        cid = int(ids[np.argmax(counts)])
        rows = v.layout[v.layout[:, 0] == cid]
        cells = _cells(rows)
        lay = np.array([[p, y, x, t] for (p, y, x), t in
                        zip(cells, rows[:, 4].tolist(), strict=True)], dtype=np.int64)
        out.update(cluster=cid, cells=cells, clusters=len(ids),
                   image=images.put(f"pz-{v.target}-{v.stamp_ns}-{cid}",
                                    lambda: render_layout(v.pieces, lay)))
    return out


def _slam(sv: SlamView) -> dict[str, Any] | None:
    if sv.geometry is None and sv.pose is None:
        return None
    g = sv.geometry
    return {"geometry": None if g is None else {"x0": g.x0, "y0": g.y0, "delta": g.delta,
                                                 "rows": g.rows, "cols": g.cols},
            "map_seq": sv.map_seq, "robot": sv.robot, "pose": sv.pose,
            "headset": None if sv.headset is None else list(sv.headset),
            "seen_robot": None if sv.seen_robot is None else list(sv.seen_robot),
            "edits": sv.edits,
            "mapper_on": sv.mapper_on, "finished": sv.finished, "walk": sv.walk}


def _presence(p: Presence, now_ns: int) -> dict[str, Any]:
    return {"state": p.state, "reason": p.reason, "since_s": round(p.since_ns / 1e9, 1),
            "for_s": round(max(now_ns - p.since_ns, 0) / 1e9, 1), "said": p.said}


def _served(s: Served | None) -> dict[str, Any]:
    """What this person's time bought an agent (`reducer.Served`)."""
    s = s or Served()
    return {"answered": s.answered, "spent_s": round(s.spent_ns / 1e9, 1),
            "alone": s.alone}


def _agents(state: ConsoleState, now_ns: int, wall_ns: int) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    state_now_s = now_ns / 1e9
    for agent, v in sorted(state.agents.items()):
        status = v.status
        presence = state.presence.get(agent)
        if agent == state.agent_id:  # its own hello and heartbeats never come back to it
            out.append({"id": agent, "kind": "console", "status": "alive",
                        "detail": "this console", "last_s": round(state_now_s, 1),
                        "silent_s": None, **_served(state.served.get(agent)),
                        "availability": _presence(presence or Presence(), now_ns)})
            continue
        if status == "alive" and wall_ns and v.last_wall_ns and \
                wall_ns - v.last_wall_ns > SILENT_NS:
            status = "silent"
        out.append({"id": agent, "kind": v.kind, "status": status, "detail": v.detail,
                    "last_s": round(v.last_stamp_ns / 1e9, 1),
                    "silent_s": round(max(wall_ns - v.last_wall_ns, 0) / 1e9, 1)
                    if wall_ns and v.last_wall_ns else None,
                    **_served(state.served.get(agent)),
                    "availability": None if presence is None else
                    _presence(presence, now_ns)})
    return out


def _you(state: ConsoleState, now_ns: int) -> dict[str, Any]:
    """This person: the coordinator's estimate of them, and what their time bought in
    all (`answered`, `spent_s`, `alone` summed over the agents)."""
    served = state.served.values()
    return {**_presence(state.presence.get(state.agent_id) or Presence(), now_ns),
            "answered": sum(s.answered for s in served),
            "spent_s": round(sum(s.spent_ns for s in served) / 1e9, 1),
            "alone": sum(s.alone for s in served)}


def snapshot(state: ConsoleState, now_ns: int, images: ImageCache, wall_ns: int = 0
             ) -> dict[str, Any]:
    """`now_ns` the session's (simulated) time, `wall_ns` this machine's clock (for the
    agents' silence), both from the shell."""
    pending = sorted(state.pending.values(), key=_priority)
    return {
        "type": "state", "agent": state.agent_id, "now_s": round(now_ns / 1e9, 2),
        "pending": [_request(o, now_ns, images, state.answered.get(o.request.request_id))
                    for o in pending],
        "puzzles": [_puzzle(v, images) for _, v in sorted(state.puzzles.items())],
        "slam": _slam(state.slam),
        "agents": _agents(state, now_ns, wall_ns),
        "you": _you(state, now_ns),
        "log": state.log[-200:],
    }
