"""The SLAM projection in metres. Fed plain events with a stand-in for the Rerun stream:
a drawn line shows exactly the cells the coordinator changed, at their centres, and the
trajectory, logged in pieces of bounded size, adds up to the whole track. Written to an
.rrd and read back: a pose at a cell's centre and that cell's pixel in the logged map
image coincide, through the logged transforms, with north up."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bus_schema import Envelope, Event
from bus_schema.events import AgentHello, Intervention
from bus_schema.interventions import DrawLine, SetCells
from bus_schema.slam import SlamMapDelta, SlamPose, SlamTrajectory, SlamTruth
from coordinator.slam_coordinator import SlamCoordinator
from viewer import slam_projection
from viewer.rrd import convert_events
from viewer.state import PROJECTORS, ViewState

ROWS, COLS = 40, 60
G = {"x0": -1.0, "y0": -2.0, "delta": 0.1, "rows": ROWS, "cols": COLS}


class Logged:
    """What the projection logs: entity path -> archetypes, in order."""

    def __init__(self) -> None:
        self.by_path: dict[str, list[Any]] = {}

    def log(self, path: str, what: Any, static: bool = False) -> None:
        self.by_path.setdefault(path, []).append(what)


def _project(rec: Logged, st: ViewState, source: str, seq: int, body: Event) -> None:
    PROJECTORS[type(body)](rec, st, Envelope("s", source, seq, seq * 1000, body))  # type: ignore[arg-type]


def _keyframe(layer: str, g: dict[str, Any], values: np.ndarray | None = None
              ) -> SlamMapDelta:
    if values is None:
        values = np.full(g["rows"] * g["cols"], -1, np.int8)
    return SlamMapDelta(layer, 0, True, g["x0"], g["y0"], g["delta"], g["rows"],  # type: ignore[arg-type]
                        g["cols"], np.zeros(0, np.int64), values)


def test_a_drawn_line_shows_the_cells_the_coordinator_changed() -> None:
    coord = SlamCoordinator()
    state = coord.init("coordinator", {"geometry": G, "supervisors": ["supervisor"]}, 1)
    rec, st = Logged(), ViewState()
    envs = [Envelope("s", "robot", 0, 1, AgentHello("robot", "robot", {}, 0, "v")),
            Envelope("s", "robot", 1, 2, _keyframe("robot", G))]
    for k, body in enumerate([DrawLine(3, 2, 11, 37), SetCells(np.array([[5, 5], [6, 9]],
                                                                         np.int32), True)]):
        envs.append(Envelope("s", "supervisor", k, 3 + k,
                             Intervention(f"e{k}", "coordinator", body, "supervisor")))
    changed: list[set[tuple[int, int]]] = []
    for env in envs:
        state, out = coord.step(state, env)
        for ev in out:
            if isinstance(ev, SlamMapDelta):
                _project(rec, st, "coordinator", ev.seq, ev)
                if not ev.keyframe:
                    changed.append({divmod(int(i), COLS) for i in ev.index})
        if isinstance(env.body, Intervention):
            PROJECTORS[Intervention](rec, st, env)  # type: ignore[arg-type]
    assert len(changed) == 2 and len(changed[0]) > 30
    for k, cells in enumerate(changed):
        [points] = rec.by_path[f"slam/world/edits/e{k}"]
        xy = np.stack(points.positions.as_arrow_array().to_numpy(zero_copy_only=False))
        # metres: cell (row, col) is centred at (x0 + (col + 0.5) d, y0 + (row + 0.5) d)
        uv = (xy - [G["x0"], G["y0"]]) / G["delta"] - 0.5
        np.testing.assert_allclose(uv, np.round(uv), atol=1e-4)
        shown = {(round(float(v)), round(float(u))) for u, v in uv}
        assert shown == cells


def _strips(rec: Logged, entity: str) -> list[np.ndarray]:
    """The latest line strip of `entity` and of each of its pieces, in track order."""
    pieces = sorted((int(p.rsplit("/", 1)[1]), p) for p in rec.by_path
                    if p.startswith(entity + "/"))
    out = []
    for path in [p for _, p in pieces] + [entity]:
        [strip] = rec.by_path[path][-1].strips.as_arrow_array().to_pylist()
        out.append(np.array(strip))
    return out


def test_the_trajectory_goes_out_in_bounded_pieces_that_make_the_whole_track(
        monkeypatch: pytest.MonkeyPatch) -> None:
    piece = 8
    monkeypatch.setattr(slam_projection, "TRACK_PIECE", piece)
    rec, st = Logged(), ViewState()
    rng = np.random.default_rng(5)
    track = np.cumsum(rng.normal(0, 0.05, size=(30 * piece + 5, 2)), axis=0)
    cov = np.eye(3) * 0.01
    for k, (x, y) in enumerate(track):
        _project(rec, st, "robot", k + 1, SlamPose(k, (x, y, 0.0), (x, y, 0.0), cov, 10.0,
                                                   True))
        if k == 3:  # a map arrives after the first poses: the track is in metres anyway
            _project(rec, st, "coordinator", k + 1, _keyframe("robot", G))
        if k == 20 * piece + 3:  # the global map arrives with another extent
            _project(rec, st, "coordinator", k + 1,
                     _keyframe("global", {**G, "x0": -3.0, "rows": ROWS + 10}))
    logged = [s for p, s in rec.by_path.items() if p.startswith("slam/world/robot/trajectory")]
    sizes = [len(a.strips.as_arrow_array().to_pylist()[0]) for s in logged for a in s]
    assert max(sizes) <= piece + 1
    # linear in the track: each pose its open piece, each finished piece once more (the
    # whole track every pose: about 30,000)
    assert sum(sizes) <= len(track) * (piece + 1) // 2 + 2 * len(track)
    strips = _strips(rec, "slam/world/robot/trajectory")
    assert len(strips) == 31
    for a, b in itertools.pairwise(strips):
        assert np.array_equal(a[-1], b[0])  # one line
    whole = np.concatenate([strips[0], *(s[1:] for s in strips[1:])])
    np.testing.assert_allclose(whole, track, rtol=1e-6)  # metres, whatever the maps


# ------------------------------------------------------------------ read back from .rrd


def _read_back(rrd: Path) -> dict[str, dict[str, Any]]:
    """Entity path -> component -> its latest logged value, from the file."""
    import rerun.chunk as rc

    reader = rc.RrdReader(rrd)
    [recording] = reader.recordings()
    latest: dict[str, dict[str, Any]] = {}
    for chunk in reader.store(store=recording).stream():
        batch = chunk.to_record_batch()
        order = batch.column("event").to_pylist() if "event" in batch.schema.names else None
        for name in batch.schema.names:
            if ":" not in name:
                continue
            values = batch.column(name).to_pylist()
            k = int(np.argmax(order)) if order else len(values) - 1
            if values[k] is not None:
                latest.setdefault(chunk.entity_path, {})[name] = values[k]
    return latest


def _to_view(comps: dict[str, dict[str, Any]], entity: str, xy: np.ndarray) -> np.ndarray:
    """Points of `entity` in the SLAM view's frame (its origin `slam`): every logged
    translation and scale from the entity up to the origin, innermost first."""
    out = np.asarray(xy, np.float64).reshape(-1, 2)
    path = entity
    while path != "/slam":
        c = comps.get(path, {})
        if "Transform3D:scale" in c:
            out = out * np.asarray(c["Transform3D:scale"][0][:2])
        if "Transform3D:translation" in c:
            out = out + np.asarray(c["Transform3D:translation"][0][:2])
        path = path.rsplit("/", 1)[0]
    return out


def _decode(comps: dict[str, Any]) -> np.ndarray:
    import cv2

    [blob] = comps["EncodedImage:blob"]
    img = cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    return img


def test_a_pose_at_a_cells_centre_lands_on_that_cells_pixel(tmp_path: Path) -> None:
    x0, y0, d = G["x0"], G["y0"], G["delta"]
    south, north = (3, 5), (31, 50)  # (row, col): row 0 is the grid's first row, y0
    values = np.full(ROWS * COLS, 0, np.int8)
    values[south[0] * COLS + south[1]] = 100  # the one occupied cell
    values[north[0] * COLS + north[1]] = -1   # the one unknown cell
    at = (x0 + (south[1] + 0.5) * d, y0 + (south[0] + 0.5) * d)
    cov = np.eye(3) * 0.01
    events = [
        Envelope("s", "robot", 0, 0, AgentHello("robot", "robot", {}, 0, "v")),
        Envelope("s", "coordinator", 0, 1, _keyframe("global", G, values)),
        Envelope("s", "robot", 1, 2, SlamPose(0, (*at, 0.3), (*at, 0.3), cov, 10.0, True,
                                              particles=np.array([[*at, 0.3]]))),
        Envelope("s", "world", 0, 3, SlamTruth(0, (*at, 0.3), (*at, 0.0))),
        Envelope("s", "robot", 2, 4, SlamTrajectory(np.array([0]), np.array([[*at, 0.3]]))),
    ]
    rrd = tmp_path / "map.rrd"
    convert_events(events, rrd)
    comps = _read_back(rrd)
    image = comps["/slam/world/map/global"]
    np.testing.assert_allclose(image["Transform3D:translation"][0], [x0, y0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(image["Transform3D:scale"][0], [d, d, 1.0], rtol=1e-6)
    img = _decode(image)
    assert img.shape == (ROWS, COLS)
    [[v, u]] = np.argwhere(img == 0)  # the occupied cell's pixel, wherever it went
    [[vn, un]] = np.argwhere(img == 128)  # the unknown one's
    pixel = _to_view(comps, "/slam/world/map/global", np.array([u + 0.5, v + 0.5]))
    for entity, comp in [("/slam/world/robot/pose", "Points2D:positions"),
                         ("/slam/world/robot/particles", "Points2D:positions"),
                         ("/slam/world/headset", "Points2D:positions"),
                         ("/slam/world/truth/trajectory", "LineStrips2D:strips"),
                         ("/slam/world/robot/result", "LineStrips2D:strips")]:
        xy = np.array(comps[entity][comp], np.float64).reshape(-1, 2)
        np.testing.assert_allclose(xy, [at], rtol=1e-6)  # logged in metres
        np.testing.assert_allclose(_to_view(comps, entity, xy), pixel, atol=1e-5)
    # north up: the northern cell's pixel is higher on screen (smaller view y, a 2D
    # view's y pointing down) and east is right
    north_px = _to_view(comps, "/slam/world/map/global", np.array([un + 0.5, vn + 0.5]))
    assert north_px[0, 1] < pixel[0, 1] and north_px[0, 0] > pixel[0, 0]
    np.testing.assert_allclose(
        _to_view(comps, "/slam/world", np.array([x0 + (north[1] + 0.5) * d,
                                                 y0 + (north[0] + 0.5) * d])),
        north_px, atol=1e-5)
