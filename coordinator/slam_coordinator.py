"""The JISA coordinator with the SLAM SA-interaction handler's map mergers.

It holds the JISA coordinator (`coordinator.jisac.Coordinator`: SC handler, SA
routing), which does everything but the maps, and adds the maps: it folds the robot's
and the headset's `slam.map_delta` streams into their grids, keeps the supervisor's
map edits (interventions addressed to `coordinator`: `map.set_cells`, `map.draw_line`,
`map.free_region`) in an edit layer, and runs the two mergers of `coordinator.map_merger`:

- on a headset delta or an edit: the AR map merger (robot + headset + edits), then the
  global merger with the current robot map;
- on a robot delta: the global merger of the last AR merge with the newest robot map.

The global map goes out as `slam.map_delta` (layer `global`) whenever it changed, as
changed cells with a keyframe every `keyframe_every` deltas. An edit that names a cell
outside the map is rejected with an `error` event and changes nothing.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from agents.grid.deltas import next_delta
from agents.grid.edits import edit_cells
from agents.grid.geometry import Grid, GridGeometry, geometry_of, paste, unknown_grid
from bus_schema import Envelope, Event, key_expr
from bus_schema.events import Intervention
from bus_schema.interventions import DrawLine, FreeRegion, SetCells
from bus_schema.slam import SlamMapDelta
from coordinator.jisac import COORDINATOR_ID, Coordinator, CoordinatorState, _reject
from coordinator.map_merger import ar_merge, global_merge


@dataclass
class MapState:
    geometry: GridGeometry
    keyframe_every: int
    robot_id: str
    headset_id: str
    robot: Grid
    robot_src: Grid | None
    headset: Grid
    edits: Grid
    ar: Grid
    robot_ref: Grid
    global_map: Grid
    published: Grid | None = None
    seq: int = 0


@dataclass
class SlamCoordinatorState:
    base: CoordinatorState
    maps: MapState


class SlamCoordinator:
    """The JISA coordinator (composed, not inherited: its state is the coordinator's
    state beside the maps) plus the SA-interaction handler's map mergers."""

    kind = "slam-coordinator"
    wants_clock = False

    def __init__(self) -> None:
        self.jisac = Coordinator()

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> SlamCoordinatorState:
        base = self.jisac.init(agent_id, config, seed)
        geom = geometry_of(config)
        u = unknown_grid(geom)
        maps = MapState(geom, int(config.get("keyframe_every", 10)),
                        str(config.get("robot", "robot")), str(config.get("headset", "arhmd")),
                        u.copy(), None, u.copy(), u.copy(), u.copy(), u.copy(), u.copy())
        return SlamCoordinatorState(base, maps)

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        base = tuple(self.jisac.subscriptions(session, agent_id, config))
        return (*base,
                key_expr(session, str(config.get("robot", "robot")), SlamMapDelta.STREAM),
                key_expr(session, str(config.get("headset", "arhmd")), SlamMapDelta.STREAM))

    def digest(self, state: SlamCoordinatorState) -> str:
        h = hashlib.sha256(self.jisac.digest(state.base).encode())
        h.update(state.maps.global_map.tobytes())
        return h.hexdigest()[:16]

    def step(self, state: SlamCoordinatorState, env: Envelope
             ) -> tuple[SlamCoordinatorState, Sequence[Event]]:
        b, m = env.body, state.maps
        if isinstance(b, SlamMapDelta):
            return state, self._delta(state, env, b)
        if isinstance(b, Intervention) and b.target == COORDINATOR_ID and \
                isinstance(b.body, SetCells | DrawLine | FreeRegion):
            cells = edit_cells(b.body, m.geometry.rows, m.geometry.cols)
            if isinstance(cells, str):
                return state, [_reject(env, f"map edit rejected: {cells}")]
            before = len(state.base.map_edits)
            _, out = self.jisac.step(state.base, env)
            if len(state.base.map_edits) == before:
                return state, out
            index, value = cells
            m.edits.reshape(-1)[index] = value
            return state, [*out, *self._merge(m, ar=True)]
        _, out = self.jisac.step(state.base, env)
        return state, out

    def _delta(self, state: SlamCoordinatorState, env: Envelope, d: SlamMapDelta
               ) -> list[Event]:
        m = state.maps
        if env.source not in (m.robot_id, m.headset_id) or d.layer == "global":
            return []
        src = GridGeometry(d.x0, d.y0, d.delta, d.rows, d.cols)
        try:
            if env.source == m.robot_id:
                m.robot_src = d.fold(m.robot_src)
                m.robot = paste(m.robot_src, src, m.geometry)
                return self._merge(m, ar=False)
            if src != m.geometry:
                return [_reject(env, f"headset grid {src} is not the shared {m.geometry}",
                                "MapError")]
            m.headset = d.fold(m.headset)
        except ValueError as exc:
            return [_reject(env, str(exc), "MapError")]
        return self._merge(m, ar=True)

    @staticmethod
    def _merge(m: MapState, ar: bool) -> list[Event]:
        if ar:
            m.ar = ar_merge(m.robot, m.headset, m.edits)
            m.robot_ref = m.robot.copy()
        m.global_map = global_merge(m.ar, m.robot_ref, m.robot)
        ev = next_delta("global", m.seq, m.keyframe_every, m.geometry, m.published,
                        m.global_map)
        if ev is None:
            return []
        m.published = m.global_map.copy()
        m.seq += 1
        return [ev]
