"""The SLAM projection fed plain events, with a stand-in for the Rerun stream: a drawn
line shows exactly the cells the coordinator changed, and the trajectory, logged in
pieces of bounded size, adds up to the whole track in the current pixels."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest

from bus_schema import Envelope, Event
from bus_schema.events import AgentHello, Intervention
from bus_schema.interventions import DrawLine, SetCells
from bus_schema.slam import SlamMapDelta, SlamPose
from coordinator.slam_coordinator import SlamCoordinator
from viewer import slam_projection
from viewer.state import PROJECTORS, ViewState

ROWS, COLS = 40, 60
G = {"x0": -1.0, "y0": -2.0, "delta": 0.1, "rows": ROWS, "cols": COLS}


class Logged:
    """What the projection logs: entity path -> archetypes, in order."""

    def __init__(self) -> None:
        self.by_path: dict[str, list[Any]] = {}

    def log(self, path: str, what: Any) -> None:
        self.by_path.setdefault(path, []).append(what)


def _project(rec: Logged, st: ViewState, source: str, seq: int, body: Event) -> None:
    PROJECTORS[type(body)](rec, st, Envelope("s", source, seq, seq * 1000, body))  # type: ignore[arg-type]


def _unknown_keyframe(layer: str, g: dict[str, Any]) -> SlamMapDelta:
    return SlamMapDelta(layer, 0, True, g["x0"], g["y0"], g["delta"], g["rows"],  # type: ignore[arg-type]
                        g["cols"], np.zeros(0, np.int64),
                        np.full(g["rows"] * g["cols"], -1, np.int8))


def test_a_drawn_line_shows_the_cells_the_coordinator_changed() -> None:
    coord = SlamCoordinator()
    state = coord.init("coordinator", {"geometry": G, "supervisors": ["supervisor"]}, 1)
    rec, st = Logged(), ViewState()
    envs = [Envelope("s", "robot", 0, 1, AgentHello("robot", "robot", {}, 0, "v")),
            Envelope("s", "robot", 1, 2, _unknown_keyframe("robot", G))]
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
        [points] = rec.by_path[f"slam/edits/e{k}"]
        px = np.stack(points.positions.as_arrow_array().to_numpy(zero_copy_only=False))
        shown = {(ROWS - 1 - int(v - 0.5), int(u - 0.5)) for u, v in px}
        assert np.allclose(px % 1, 0.5) and shown == cells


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
    _project(rec, st, "coordinator", 0, _unknown_keyframe("robot", G))
    rng = np.random.default_rng(5)
    track = np.cumsum(rng.normal(0, 0.05, size=(30 * piece + 5, 2)), axis=0)
    cov = np.eye(3) * 0.01
    for k, (x, y) in enumerate(track):
        _project(rec, st, "robot", k + 1, SlamPose(k, (x, y, 0.0), (x, y, 0.0), cov, 10.0,
                                                   True))
        if k == 20 * piece + 3:  # the global map arrives with another extent
            _project(rec, st, "coordinator", k + 1,
                     _unknown_keyframe("global", {**G, "x0": -3.0, "rows": ROWS + 10}))
    logged = [s for p, s in rec.by_path.items() if p.startswith("slam/robot/trajectory")]
    sizes = [len(a.strips.as_arrow_array().to_pylist()[0]) for s in logged for a in s]
    assert max(sizes) <= piece + 1
    # linear in the track: each pose its open piece, each finished piece once more, and
    # all of them again when the geometry changes (the whole track every pose: about 30,000)
    assert sum(sizes) <= len(track) * (piece + 1) * 3 // 2 + 2 * len(track)
    strips = _strips(rec, "slam/robot/trajectory")
    assert len(strips) == 31
    for a, b in itertools.pairwise(strips):
        assert np.array_equal(a[-1], b[0])  # one line
    whole = np.concatenate([strips[0], *(s[1:] for s in strips[1:])])
    x0, y0, delta, rows = -3.0, -2.0, 0.1, ROWS + 10  # the global map's pixels
    expect = np.column_stack([(track[:, 0] - x0) / delta, rows - (track[:, 1] - y0) / delta])
    np.testing.assert_allclose(whole, expect, rtol=1e-6)
