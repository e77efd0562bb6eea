"""The SLAM projection fed plain events, with a stand-in for the Rerun stream: a drawn
line shows exactly the cells the coordinator changed."""

from __future__ import annotations

from typing import Any

import numpy as np

from bus_schema import Envelope, Event
from bus_schema.events import AgentHello, Intervention
from bus_schema.interventions import DrawLine, SetCells
from bus_schema.slam import SlamMapDelta
from coordinator.slam_coordinator import SlamCoordinator
from viewer.projection import PROJECTORS, ViewState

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

