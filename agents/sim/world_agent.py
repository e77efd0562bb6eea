"""The world simulator as a clock-driven reducer: the true robot, its wheel odometry
and its LiDAR, and the headset carried by the supervisor.

Theory of operation. On every clock tick the robot moves by its last velocity command
(`slam.cmd` from the robot agent, held until the next one) over the time since the
previous tick; the true pose integrates it exactly, the odometry with the noise model
of `agents.sim.robot.DiffDrive` (distance noise, turn noise, drift per metre, a
systematic turn bias). Every `scan_every` ticks the LiDAR is ray cast at the true pose
(`Lidar.scan`) and published as `slam.scan` with the odometry pose, together with
`slam.truth` (true robot pose and headset pose). The headset follows the supervisor's
`slam.walk` route at walking speed (a person turns where they like: its heading is the
direction of travel). No collision model: the robot goes where it is told.

Tele-operated runs (`teleop: true`, the paper's loop experiments): the world drives
the true robot along the scenario's path itself (turn on the spot, then drive, as
`agents.sim.robot.drive`), halts it while the robot's last command says
`awaiting pose`, and publishes `slam.finished` at the end of the path.

Everything random comes from one generator seeded from the agent seed.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.robot.motion_model import compose
from agents.sim.lidar import Lidar
from agents.sim.robot import DiffDrive
from agents.sim.scenarios import LIDAR_HEIGHT, scenario
from agents.sim.world import World
from bus_schema import Envelope, Event, key_expr
from bus_schema.events import Clock, rejection
from bus_schema.slam import SlamCmd, SlamFinished, SlamScan, SlamTruth, SlamWalk, pose_of

FloatArray = NDArray[np.float64]



@dataclass
class WorldState:
    world: World
    lidar: Lidar
    robot: DiffDrive
    rng: np.random.Generator
    scan_rng: np.random.Generator
    scan_every: int
    truth: FloatArray
    odom: FloatArray
    headset: FloatArray
    v: float = 0.0
    w: float = 0.0
    route: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    paused: bool = False
    speed: float = 1.0
    teleop: FloatArray | None = None
    halted: bool = False
    finished: bool = False
    idle: bool = False
    """The session's SLAM part is over (`slam.finished` from `finished_by`): no more
    ticks needed."""
    finished_by: str = "supervisor"
    ticks: int = 0
    scans: int = 0
    last_ns: int | None = None


def start_pose(name: str) -> tuple[float, float, float]:
    """The scenario's first waypoint, heading towards the second (as `simulate`)."""
    p = scenario(name).path
    return (float(p[0, 0]), float(p[0, 1]),
            math.atan2(p[1, 1] - p[0, 1], p[1, 0] - p[0, 0]))


class WorldAgent:
    kind = "world"
    wants_clock = True

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> WorldState:
        name = str(config.get("scenario", "arena"))
        sc = scenario(name)
        start = np.asarray(config.get("start", start_pose(name)), dtype=np.float64)
        headset = np.asarray(config.get("headset", (start[0] - 0.5, start[1], 0.0)),
                             dtype=np.float64)
        lidar = Lidar.for_range_set(str(config.get("laser_range", "C")),
                                    mount_height=LIDAR_HEIGHT)
        ss = np.random.SeedSequence(seed)
        motion, scan = ss.spawn(2)
        return WorldState(world=sc.world, lidar=lidar, robot=sc.robot,
                          rng=np.random.default_rng(motion),
                          scan_rng=np.random.default_rng(scan),
                          scan_every=int(config.get("scan_every", sc.scan_every)),
                          truth=start.copy(), odom=start.copy(), headset=headset,
                          teleop=sc.path[1:].astype(np.float64).copy()
                          if config.get("teleop", False) else None,
                          finished_by=str(config.get("finished_by", "supervisor")))

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return (key_expr(session, "*", SlamCmd.STREAM), key_expr(session, "*", SlamWalk.STREAM),
                key_expr(session, str(config.get("finished_by", "supervisor")),
                         SlamFinished.STREAM))

    def wants_ticks(self, state: WorldState) -> bool:
        return not (state.idle or state.finished)

    def digest(self, state: WorldState) -> str:
        h = hashlib.sha256(state.truth.tobytes() + state.odom.tobytes()
                           + state.headset.tobytes())
        h.update(f"{state.ticks}:{state.scans}:{state.v}:{state.w}".encode())
        return h.hexdigest()[:16]

    def step(self, state: WorldState, env: Envelope) -> tuple[WorldState, Sequence[Event]]:
        b = env.body
        if isinstance(b, SlamCmd):
            state.v, state.w = float(b.v), float(b.w)
            state.halted = b.reason == "awaiting pose"
            return state, ()
        if isinstance(b, SlamWalk):
            if b.route.size and b.route.shape[1] != 2:
                return state, [rejection(env, f"a route is (K, 2) waypoints (x, y), not an "
                                              f"array of shape {b.route.shape}")]
            if len(b.route):
                state.route = np.asarray(b.route, dtype=np.float64).reshape(-1, 2)
            state.paused, state.speed = bool(b.paused), float(b.speed)
            return state, ()
        if isinstance(b, SlamFinished) and env.source == state.finished_by:
            state.idle = True
            return state, ()
        if isinstance(b, Clock):
            return state, self._tick(state, env.stamp_ns)
        return state, ()

    def _tick(self, state: WorldState, now_ns: int) -> list[Event]:
        dt = 0.0 if state.last_ns is None else (now_ns - state.last_ns) / 1e9
        state.last_ns = now_ns
        out: list[Event] = []
        if dt > 0:
            if state.teleop is not None:
                self._teleop(state, dt)
            self._move_robot(state, dt)
            self._move_headset(state, dt)
        if state.teleop is not None and not len(state.teleop) and not state.finished:
            state.finished = True
            out.append(SlamFinished(detail="end of the tele-operated path"))
        state.ticks += 1
        if (state.ticks - 1) % state.scan_every:
            return out
        ranges = state.lidar.scan(state.world, state.truth, state.scan_rng)
        angles = state.lidar.angles
        k = state.scans
        state.scans += 1
        return [*out, SlamScan(k, ranges.astype(np.float64), float(angles[0]),
                         float(angles[1] - angles[0]), float(state.lidar.max_range),
                         pose_of(state.odom)),
                SlamTruth(k, pose_of(state.truth), pose_of(state.headset))]

    @staticmethod
    def _teleop(state: WorldState, dt: float) -> None:
        """The operator's command towards the next waypoint of the path."""
        assert state.teleop is not None
        r = state.robot
        state.v = state.w = 0.0
        while len(state.teleop) and not state.halted:
            to = state.teleop[0] - state.truth[:2]
            dist = float(np.hypot(*to))
            if dist < r.waypoint_tolerance:
                state.teleop = state.teleop[1:]
                continue
            err = float((math.atan2(to[1], to[0]) - state.truth[2] + np.pi) % (2 * np.pi)
                        - np.pi)
            max_turn = r.turn_rate * dt
            state.w = float(np.clip(err, -max_turn, max_turn)) / dt
            state.v = min(r.speed * dt, dist) / dt if abs(err) < 0.2 else 0.0
            return

    @staticmethod
    def _move_robot(state: WorldState, dt: float) -> None:
        r = state.robot
        d, dth = state.v * dt, state.w * dt
        if d == 0 and dth == 0:
            return
        state.truth = compose(state.truth, np.array([d, 0.0, dth]))
        n = state.rng.standard_normal(2)
        d_odo = d + n[0] * r.trans_noise * abs(d)
        th_odo = dth * (1 + r.rot_bias) + n[1] * (r.rot_noise * abs(dth)
                                                  + r.drift_per_m * abs(d))
        state.odom = compose(state.odom, np.array([d_odo, 0.0, th_odo]))

    @staticmethod
    def _move_headset(state: WorldState, dt: float) -> None:
        budget = state.speed * dt
        while not state.paused and len(state.route) and budget > 0:
            to = state.route[0] - state.headset[:2]
            dist = float(np.hypot(*to))
            if dist > 1e-9:
                state.headset[2] = math.atan2(to[1], to[0])
            if dist <= budget:
                state.headset[:2] = state.route[0]
                state.route = state.route[1:]
                budget -= dist
            else:
                state.headset[:2] += to / dist * budget
                budget = 0.0
