"""The robot agent as a JISA reducer: the RBPF (`agents.robot.rbpf`) on the world's
scans, its two SC attributes (paper, Table "JISA attributes in collaborative SLAM"),
and navigation to goals on the global map.

Theory of operation.
- **Pose SC.** After every full update the filter reports `N_eff` (before resampling).
  In `jisa` mode, when `N_eff / N < r_th` (or, if `spread_th` > 0, when the particle
  cloud's 1-sigma spread exceeds `spread_th` m) the robot stops (`slam.cmd` 0, 0) and sends
  a `help.request` (task `pose_estimation`, strategy `wait`: nothing moves until the
  supervisor answers) with the estimate and the particle covariance. With
  `hold_update` (default) the full update that made the robot doubt is held before
  resampling: that scan is in no map until the answer. `approve` (or `decline`) lets
  it go on as it stood (`PoseApproval`); `edit` with `{x, y, theta}` is treated as
  uncertain: `PoseCorrection(mu, Sigma)` draws every particle from N(mu, Sigma),
  scan-matches it on the held scan in its own map (with the filter's
  `correction_gate` a match may not leave the correction's 99% ellipse), weights and
  resamples, and only then draws the scan into the maps (the paper's augmented pose).
  After an answer, `cooldown_updates` full updates pass before the next request.
  Learning from answers (`learn_from_answers`, or `jisa launch --profile FILE`; the
  profile of `agents.interaction.profile`): every answer to a pose request is counted
  (an edit changed the robot's pose; an approval or a decline did not), and the three
  triggers are scaled by `threshold_scale`, `min(1, change_rate / 0.5)`: `r_th` times
  it, `spread_th` and `degenerate_travel_m` over it. A supervisor who approves nearly
  every pose is asked less and less; one who changes one pose in two or more is asked
  as before. The request's `sc_threshold` is the scaled one. A
  `robot.correct_pose` intervention corrects the pose unasked (with the filter's
  `unasked_gate`, the default, its matches kept inside the ellipse), at any time
  (with nothing held: see `agents.robot.rbpf`). Only the `r_th` test holds the
  update; a request raised by `spread_th` comes after its scan is in the maps, so an
  edit of it is applied as an unasked correction is.
- **Navigation SC.** Goals are visited in order; each is planned on the newest global
  map from the coordinator (the robot's own map until one arrives) with
  `agents.robot.planner`. A goal with no valid path sends a `help.request` (task
  `map_area`, strategy `hold_and_continue`, not blocking) and the robot moves on to the
  next goal at once. The path is re-planned every `replan_s`; a goal not reached
  within `goal_timeout_s` is given up. After the last goal: `slam.finished`. With
  `planner: false` the robot drives straight at each goal (a tele-operated run along
  a defined trajectory, as in the paper's loop experiments).
- `autonomous` mode: the same robot that never asks.
- `teleop: true`: the operator drives (the world follows the scenario's path); the
  robot only stops it while a pose request is open (`slam.cmd` reason
  `awaiting pose`, then `resume`).
- `filter`: further SlamConfig fields for the RBPF, e.g. `{"unbiased_refine": false}`
  for the single-stage filter (the particles, the laser range and the grid stay the
  agent's own keys).

- `world_halts: false` (a recorded log, `agents.sim.log_world`): the world cannot stop
  for a pose request; the log plays on. While a pose request is open the robot keeps
  the scans that arrive (`waiting_scans`) and feeds the filter none of them: the
  filter stays at the scan it asked at, its update held there. The answer is applied
  at that scan (approval, or the supervisor's pose drawn, matched and weighted on the
  held scan, as with a halted world), and then the kept scans go through the filter
  in their order, with their own stamps, as if they had just arrived; should one of
  them make the robot ask again, the rest wait for that answer. The world's end of
  the log waits for the same. So every scan is filtered once, in log order, and the
  outputs depend only on the inputs and their order: replay gives them byte for byte.
  The price is latency: the poses of the scans kept are published late, at the answer.

- **Result.** On finishing (after the last goal, or when the world says the
  tele-operated path is driven) the robot publishes `slam.trajectory`, the best
  particle's own path, then `slam.finished`.

States: driving -> (awaiting_pose <-> driving) -> finished.
"""

from __future__ import annotations

import hashlib
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.grid.deltas import delta_event
from agents.grid.geometry import GridGeometry, geometry_of, paste
from agents.interaction.profile import AnswerProfile, changed, profile_of, threshold_scale
from agents.robot.config import AGENT_OWN_FIELDS, LASER_RANGE_SETS, SlamConfig
from agents.robot.events import LaserScan, MapDelta, PoseApproval, PoseCorrection, PoseEstimate
from agents.robot.motion_model import wrap_angle
from agents.robot.planner import PlannerConfig, plan
from agents.robot.rbpf import RBPF
from bus_schema import Envelope, Event, key_expr
from bus_schema.events import (
    COORDINATOR,
    Error,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
    routed_to_agents,
)
from bus_schema.interventions import CorrectPose
from bus_schema.slam import (
    SlamCmd,
    SlamFinished,
    SlamMapDelta,
    SlamPose,
    SlamScan,
    SlamTrajectory,
    pose_of,
)
from bus_schema.tasks import MAP_AREA, POSE_ESTIMATION

#: Default SC threshold on N_eff / N (see docs/slam-jisa.md for its calibration).
DEFAULT_R_TH = 0.5
#: Default SC threshold on the particle cloud's spread (m, 1-sigma along its major
#: axis); 0 switches that trigger off (see docs/slam-jisa.md for its calibration).
DEFAULT_SPREAD_TH = 0.0

FloatArray = NDArray[np.float64]


def pose_spread(covariance: Any) -> float:
    """1-sigma spread (m) of the particle cloud along its major axis: the square root
    of the largest eigenvalue of the xy block of the weighted covariance."""
    c = np.asarray(covariance, dtype=np.float64)[:2, :2]
    return float(np.sqrt(max(float(np.linalg.eigvalsh(c)[-1]), 0.0)))



@dataclass
class RobotState:
    agent_id: str
    mode: str
    slam: RBPF
    geometry: GridGeometry
    r_th: float
    spread_th: float
    hold_update: bool
    cooldown_updates: int
    correction_sigma: FloatArray
    goals: FloatArray
    planner: PlannerConfig
    replan_ns: int
    goal_timeout_ns: int
    use_planner: bool
    teleop: bool
    speed: float
    turn_rate: float
    phase: str = "driving"
    goal: int = 0
    path: FloatArray | None = None
    planned_ns: int = -1
    goal_started_ns: int = -1
    pose: FloatArray = field(default_factory=lambda: np.zeros(3))
    last_estimate: PoseEstimate | None = None
    global_map: NDArray[np.int8] | None = None
    own_map: NDArray[np.int8] | None = None
    own_src: NDArray[np.int8] | None = None
    pending: str | None = None
    updates_since_answer: int = 1 << 30
    requests: int = 0
    cmd: tuple[float, float] = (0.0, 0.0)
    sent_cmd: tuple[float, float, str] = (0.0, 0.0, "")
    counts: Counter[str] = field(default_factory=Counter)
    #: the world's id of every scan the filter has consumed, in order
    scan_ids: list[int] = field(default_factory=list)
    world: str = "world"
    #: How long a pose request waits for an answer before the robot goes on with its
    #: own estimate (0: it waits, as in the paper)
    pose_timeout_ns: int = 0
    #: A second SC (the paper's future work: SC metrics other than N_eff): metres the
    #: robot may travel on degenerate matches (``scan_matcher.degeneracy`` below
    #: ``degeneracy_ratio``: a corridor that pins it across, not along) before it asks
    #: for its pose, before the drift along it grows (0: off)
    degenerate_travel_m: float = 0.0
    degeneracy_ratio: float = 0.1
    #: metres travelled on degenerate matches since the last answer
    degenerate_m: float = 0.0
    #: the pose of the last full update (for the distance travelled since)
    last_update_pose: FloatArray | None = None
    #: False on a recorded log: the world plays on while a pose request is open
    world_halts: bool = True
    #: the scans that arrived while a pose request was open (`world_halts` false), in
    #: their order: filtered after the answer
    waiting_scans: list[Envelope] = field(default_factory=list)
    #: the world's end of the log came while scans were waiting: finish after them
    finish_after: str | None = None
    #: learning from answers: the supervisor's answer profile, from the config's
    #: `profile` and updated with every answer to a pose request (None: no learning)
    learned: AnswerProfile | None = None


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _whole(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


#: The robot's config keys a user may set on a session (`jisa launch --robot KEY=VALUE`):
#: what each value must be, and the check. When it asks: `r_th` (N_eff threshold),
#: `spread_th` (the spread trigger), `cooldown_updates`, and the degeneracy trigger
#: (`degenerate_travel_m`, `degeneracy_ratio`), `learn_from_answers` (those three
#: scaled by what the answers bought); how it takes an answer: `hold_update`,
#: `correction_sigma` (x, y, theta), `pose_timeout_s`; its filter: `particles`, `filter`
#: (SlamConfig fields, checked when the robot is built). The other keys belong to the
#: scenario (its world, grid, start and goals).
USER_KEYS: dict[str, tuple[str, Callable[[Any], bool]]] = {
    "r_th": ("a number >= 0", lambda v: _number(v) and v >= 0),
    "spread_th": ("a number >= 0", lambda v: _number(v) and v >= 0),
    "cooldown_updates": ("a whole number >= 0", lambda v: _whole(v) and v >= 0),
    "degenerate_travel_m": ("a number >= 0", lambda v: _number(v) and v >= 0),
    "degeneracy_ratio": ("a number in [0, 1]", lambda v: _number(v) and 0 <= v <= 1),
    "learn_from_answers": ("true or false", lambda v: isinstance(v, bool)),
    "hold_update": ("true or false", lambda v: isinstance(v, bool)),
    "correction_sigma": ("three numbers > 0 (m, m, rad)",
                         lambda v: isinstance(v, list | tuple) and len(v) == 3
                         and all(_number(x) and x > 0 for x in v)),
    "pose_timeout_s": ("a number >= 0", lambda v: _number(v) and v >= 0),
    "particles": ("a whole number >= 1", lambda v: _whole(v) and v >= 1),
    "filter": ("an object of SlamConfig fields", lambda v: isinstance(v, Mapping)),
}


def check_user_value(key: str, value: Any) -> None:
    """ValueError (naming what `USER_KEYS` asks) unless `value` suits the user key `key`."""
    what, ok = USER_KEYS[key]
    if not ok(value):
        raise ValueError(f"{key} must be {what}, not {value!r}")


def _error(env: Envelope, reason: str) -> Error:
    return Error(stage="reducer", error_type="RobotRejected", reason=reason,
                 rejected_key=env.key, rejected_id=env.id)


def _with_filter_options(cfg: SlamConfig, options: Any) -> SlamConfig:
    """`cfg` with the config's `filter` entries (further SlamConfig fields, e.g.
    `unbiased_refine`); the grid and the laser range stay the agent's own."""
    if not isinstance(options, Mapping):
        raise ValueError(f"filter must be a mapping of SlamConfig fields, not {options!r}")
    known = set(SlamConfig.__dataclass_fields__) - AGENT_OWN_FIELDS
    unknown = sorted(set(options) - known)
    if unknown:
        raise ValueError(f"filter: unknown or not settable field(s) {unknown}; settable: "
                         f"{', '.join(sorted(known))}")
    return cfg.replace(**options)


class RobotAgent:
    kind = "robot"
    wants_clock = False

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> RobotState:
        mode = str(config.get("mode", "jisa"))
        if mode not in ("autonomous", "jisa"):
            raise ValueError(f"mode must be autonomous or jisa, not {mode!r}")
        g = geometry_of(config)
        start = np.asarray(config["start"], dtype=np.float64)
        laser = config.get("laser_range", "C")
        # None: GMapping's own maxUrange / maxRange (a real scanner's log, as `jisa slam
        # run` runs it); else one of the paper's laser range sets.
        urange, mrange = (SlamConfig.max_urange, SlamConfig.max_range) if laser is None \
            else LASER_RANGE_SETS[str(laser)]
        cfg = SlamConfig(particles=int(config.get("particles", 30)), max_urange=urange,
                         max_range=mrange, delta=g.delta,
                         xmin=g.x0 - start[0], ymin=g.y0 - start[1],
                         xmax=g.xmax - g.delta - start[0], ymax=g.ymax - g.delta - start[1])
        cfg = _with_filter_options(cfg, config.get("filter", {}))
        sig = np.asarray(config.get("correction_sigma", (0.05, 0.05, math.radians(2.0))),
                         dtype=np.float64)
        learned = profile_of(config)
        return RobotState(
            agent_id=agent_id, mode=mode,
            slam=RBPF(cfg, seed % (1 << 63), (float(start[0]), float(start[1]),
                                              float(start[2]))),
            geometry=g, r_th=float(config.get("r_th", DEFAULT_R_TH)),
            spread_th=float(config.get("spread_th", DEFAULT_SPREAD_TH)),
            hold_update=bool(config.get("hold_update", True)),
            cooldown_updates=int(config.get("cooldown_updates", 3)),
            correction_sigma=np.diag(sig ** 2),
            goals=np.asarray(config.get("goals", ()), dtype=np.float64).reshape(-1, 2),
            planner=PlannerConfig(radius=float(config.get("radius", 0.25))),
            replan_ns=int(float(config.get("replan_s", 5.0)) * 1e9),
            goal_timeout_ns=int(float(config.get("goal_timeout_s", 90.0)) * 1e9),
            use_planner=bool(config.get("planner", True)),
            teleop=bool(config.get("teleop", False)),
            world=str(config.get("world", "world")),
            speed=float(config.get("speed", 0.5)), turn_rate=float(config.get("turn_rate", 0.8)),
            pose=start.copy(),
            pose_timeout_ns=int(float(config.get("pose_timeout_s", 0.0)) * 1e9),
            degenerate_travel_m=float(config.get("degenerate_travel_m", 0.0)),
            degeneracy_ratio=float(config.get("degeneracy_ratio", 0.1)),
            world_halts=bool(config.get("world_halts", True)), learned=learned)

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        world = str(config.get("world", "world"))
        teleop = (key_expr(session, world, SlamFinished.STREAM),) \
            if config.get("teleop", False) else ()
        return (key_expr(session, "*", SlamScan.STREAM),
                *teleop,
                key_expr(session, COORDINATOR, SlamMapDelta.STREAM),
                *routed_to_agents(session))

    def digest(self, state: RobotState) -> str:
        h = hashlib.sha256(f"{state.phase}:{state.goal}:{state.pending}:{state.requests}:"
                           f"{state.cmd}".encode())
        h.update(state.slam.digest().encode())
        if not state.world_halts:
            h.update(f"{len(state.waiting_scans)}:{state.finish_after}".encode())
        if state.learned is not None:
            h.update(repr(state.learned.digest_part()).encode())
        return h.hexdigest()[:16]

    # ------------------------------------------------------------ dispatch

    def step(self, state: RobotState, env: Envelope) -> tuple[RobotState, Sequence[Event]]:
        b = env.body
        if isinstance(b, SlamScan):
            if not state.world_halts and state.phase == "awaiting_pose" and \
                    self._scan_error(state, b) is None:
                state.waiting_scans.append(env)
                state.counts["scans_kept_waiting"] += 1
                return state, ()
            return state, self._scan(state, env, b)
        if isinstance(b, SlamMapDelta):
            if b.layer == "global" and env.source == COORDINATOR:
                try:
                    state.global_map = b.fold(state.global_map)
                except ValueError as exc:
                    return state, [_error(env, str(exc))]
            return state, ()
        if isinstance(b, HelpResponse | HelpTimeout):
            return state, self._answer(state, env, b)
        if isinstance(b, SlamFinished):
            # The operator has driven the whole path (tele-operated runs).
            if state.teleop and env.source == state.world:
                if not state.world_halts and (state.waiting_scans
                                              or state.phase == "awaiting_pose"):
                    state.finish_after = b.detail or "end of the log"
                    return state, ()
                return state, self._finish(state, b.detail or "end of the path")
            return state, ()
        if isinstance(b, Intervention):
            if b.target != state.agent_id:
                return state, ()
            if not isinstance(b.body, CorrectPose):
                return state, [_error(env, f"a robot takes no {type(b.body).TYPE}")]
            state.counts["unasked_corrections"] += 1
            return state, self._correct(state, env, b.body.x, b.body.y, b.body.theta)
        return state, ()

    # ------------------------------------------------------------ SLAM

    @staticmethod
    def _scan_error(state: RobotState, scan: SlamScan) -> str | None:
        """Why the filter cannot take `scan`, or None. The grids grow to cover the
        beams, so an odometry pose far off the map would allocate without bound."""
        g = state.geometry
        w, h = g.xmax - g.x0, g.ymax - g.y0
        x, y, _ = scan.odom
        if not len(scan.ranges):
            return "a scan needs at least one beam"
        if abs(scan.angle_min) > 4 * math.pi or abs(scan.angle_step) > 2 * math.pi:
            return (f"beam angles from {scan.angle_min} by {scan.angle_step} rad are not "
                    "angles of a scan")
        if not (g.x0 - w <= x <= g.xmax + w and g.y0 - h <= y <= g.ymax + h):
            return f"odometry ({x:.3g}, {y:.3g}) is far off the map"
        return None

    def _scan(self, state: RobotState, env: Envelope, scan: SlamScan) -> list[Event]:
        why = self._scan_error(state, scan)
        if why is not None:
            return [_error(env, f"scan {scan.scan} rejected: {why}")]
        n = len(scan.ranges)
        angles = np.asarray(scan.angle_min + np.arange(n) * scan.angle_step, dtype=np.float64)
        # Hold the full update for the supervisor when this one may ask (the scan
        # that makes the robot doubt goes into its map only once answered).
        holds = state.hold_update and self._may_ask(state, 1)
        ask_below = self._thresholds(state)[0] if holds else 0.0
        outs = state.slam.step(LaserScan(env.stamp_ns, scan.ranges, angles,
                                         np.asarray(scan.odom, dtype=np.float64), ask_below))
        state.scan_ids.append(int(scan.scan))
        events: list[Event] = []
        asked = False
        for o in outs:
            if isinstance(o, PoseEstimate):
                events.append(self._pose_event(state, scan.scan, o))
                if o.updated and not o.corrected:
                    state.updates_since_answer += 1
                    self._degenerate_travel(state, o)
                    asked = self._pose_sc(state, o, scan.scan, events)
            elif isinstance(o, MapDelta):
                events.append(self._map_event(state, o))
        if state.phase == "driving" and not asked and not state.teleop:
            events += self._navigate(state, env.stamp_ns)
        return self._dedupe_cmd(state, events)

    @staticmethod
    def _dedupe_cmd(state: RobotState, events: list[Event]) -> list[Event]:
        """Commands are held by the world: send one only when it changes."""
        out: list[Event] = []
        for e in events:
            if isinstance(e, SlamCmd):
                if (e.v, e.w, e.reason) == state.sent_cmd:
                    continue
                state.sent_cmd = (e.v, e.w, e.reason)
            out.append(e)
        return out

    def _pose_event(self, state: RobotState, scan: int, o: PoseEstimate) -> SlamPose:
        state.pose = np.asarray(o.pose, dtype=np.float64).copy()
        state.last_estimate = o
        # The particles as they are now: the filter has just produced `o` from them.
        return SlamPose(scan, pose_of(o.pose), pose_of(o.mean),
                        np.asarray(o.covariance, dtype=np.float64), float(o.n_eff),
                        bool(o.updated), bool(o.corrected),
                        np.array(state.slam.poses, dtype=np.float64))

    def _map_event(self, state: RobotState, d: MapDelta) -> SlamMapDelta:
        state.own_src = d.apply(state.own_src)
        state.own_map = paste(state.own_src, d.geometry, state.geometry)
        return delta_event("robot", d.seq, d.keyframe, d.geometry, d.index, d.values)

    @staticmethod
    def _degenerate_travel(state: RobotState, o: PoseEstimate) -> None:
        """Add the distance since the last full update when this update's match was
        degenerate (only while the second SC is on)."""
        if state.degenerate_travel_m <= 0:
            return
        pose = np.asarray(o.pose, dtype=np.float64)
        d = state.slam.memory.match_degeneracy
        if state.last_update_pose is not None and d is not None and \
                d < state.degeneracy_ratio:
            state.degenerate_m += float(np.hypot(*(pose[:2] - state.last_update_pose[:2])))
        state.last_update_pose = pose.copy()

    @staticmethod
    def _thresholds(state: RobotState) -> tuple[float, float, float]:
        """(`r_th`, `spread_th`, `degenerate_travel_m`) as they apply now: with learning,
        the first times the answers' `threshold_scale`, the other two over it. With the
        profile's prior and forgetting the scale stays above about 0.1 (`r_th` 0.5 not
        below 0.05); only a profile that never forgets can reach 0, which switches the
        triggers off rather than dividing by it."""
        scale = threshold_scale(state.learned, POSE_ESTIMATION)  # 1 without learning: exact
        if scale == 0.0:
            return 0.0, 0.0, 0.0
        return state.r_th * scale, state.spread_th / scale, state.degenerate_travel_m / scale

    @staticmethod
    def _may_ask(state: RobotState, ahead: int = 0) -> bool:
        """A pose request may follow the full update `ahead` updates from now."""
        return state.mode == "jisa" and state.phase == "driving" and \
            state.updates_since_answer + ahead >= state.cooldown_updates and \
            state.slam.updates + ahead > 0

    def _pose_sc(self, state: RobotState, o: PoseEstimate, scan: int,
                 events: list[Event]) -> bool:
        n = state.slam.config.particles
        ratio = o.n_eff / n
        if not self._may_ask(state):
            return False
        spread = pose_spread(o.covariance)
        r_th, spread_th, travel = self._thresholds(state)
        if ratio < r_th:
            metric, value, threshold = "n_eff_ratio", ratio, r_th
        elif 0.0 < spread_th < spread:
            metric, value, threshold = "pose_spread_m", spread, spread_th
        elif 0.0 < travel < state.degenerate_m:
            metric, value, threshold = "degenerate_travel_m", state.degenerate_m, travel
        else:
            return False
        state.requests += 1
        state.pending = f"{state.agent_id}-{state.requests}"
        state.phase = "awaiting_pose"
        state.counts[f"requests:{POSE_ESTIMATION}"] += 1
        state.counts[f"requests:{POSE_ESTIMATION}:{metric}"] += 1
        events.append(self._command(state, 0.0, 0.0, "awaiting pose"))
        events.append(HelpRequest(
            request_id=state.pending, requester=state.agent_id, task=POSE_ESTIMATION,
            sc_metric=metric, sc_value=round(float(value), 6),
            sc_threshold=round(float(threshold), 6),
            # Without an answer: wait (the paper's), or after `pose_timeout_s` go on with the
            # filter's own estimate (approve), at once when the supervisor is away.
            no_response_strategy="timeout_default" if state.pose_timeout_ns > 0 else "wait",
            timeout_ns=state.pose_timeout_ns, blocking=True,
            default_decision="approve" if state.pose_timeout_ns > 0 else None,
            payload={"pose": [round(float(v), 6) for v in o.pose],
                     "mean": [round(float(v), 6) for v in o.mean],
                     "n_eff": round(float(o.n_eff), 6), "particles": n, "scan": scan,
                     "spread_m": round(float(spread), 6)},
            arrays={"covariance": np.asarray(o.covariance, dtype=np.float64)}))
        return True

    def _correct(self, state: RobotState, env: Envelope, x: Any, y: Any, theta: Any
                 ) -> list[Event]:
        try:
            mu = np.array([float(x), float(y), float(theta)])
        except (TypeError, ValueError):
            return [_error(env, "a pose needs numbers x, y, theta")]
        if not np.all(np.isfinite(mu)):
            return [_error(env, f"pose {mu.tolist()} is not finite")]
        g = state.geometry
        if not (g.x0 <= mu[0] < g.xmax and g.y0 <= mu[1] < g.ymax):
            return [_error(env, f"pose ({mu[0]:.2f}, {mu[1]:.2f}) is outside the map")]
        mu[2] = float(wrap_angle(mu[2]))
        outs = state.slam.step(PoseCorrection(env.stamp_ns, mu, state.correction_sigma))
        state.counts["corrections"] += 1
        state.path = None  # re-plan from the corrected pose
        return self._outputs(state, outs)

    def _outputs(self, state: RobotState, outs: Sequence[PoseEstimate | MapDelta]
                 ) -> list[Event]:
        """The events of a correction or an approval (a held update resolved)."""
        scan = state.scan_ids[-1] if state.scan_ids else 0  # the world's id of the last scan
        return [self._pose_event(state, scan, o) if isinstance(o, PoseEstimate)
                else self._map_event(state, o) for o in outs]

    # ------------------------------------------------------------ answers

    def _answer(self, state: RobotState, env: Envelope, b: HelpResponse | HelpTimeout
                ) -> list[Event]:
        rid = b.request_id
        if not rid.startswith(f"{state.agent_id}-"):
            return []
        if rid == state.pending:
            state.pending = None
            state.phase = "driving"
            state.updates_since_answer = 0
            state.degenerate_m = 0.0
            if state.learned is not None and isinstance(b, HelpResponse):
                # A time-out teaches nothing of the person; an edit is counted as the
                # person's change even when its pose cannot be used.
                state.learned.update(POSE_ESTIMATION, changed(POSE_ESTIMATION, b.decision))
            out: list[Event] = []
            if isinstance(b, HelpResponse) and b.decision == "edit":
                e = b.edit if isinstance(b.edit, dict) else {}
                out = self._correct(state, env, e.get("x"), e.get("y"), e.get("theta"))
                rejected = any(isinstance(o, Error) for o in out)
                state.counts["pose_edit_rejected" if rejected else "pose_edited"] += 1
                if rejected:  # an unusable pose keeps the estimate: the held update goes on
                    out += self._outputs(state, state.slam.step(PoseApproval(env.stamp_ns)))
            else:
                state.counts["pose_kept"] += 1
                out = self._outputs(state, state.slam.step(PoseApproval(env.stamp_ns)))
            if state.teleop:
                out.append(self._command(state, 0.0, 0.0, "resume"))
                return self._dedupe_cmd(state, out + self._catch_up(state))
            return self._dedupe_cmd(state, out + self._navigate(state, env.stamp_ns))
        decision = b.decision if isinstance(b, HelpResponse) else b.outcome
        state.counts[f"{MAP_AREA}:{decision}"] += 1
        return []

    def _catch_up(self, state: RobotState) -> list[Event]:
        """The scans kept while the request was open, through the filter in their
        order, until one asks again (the rest wait for that answer); then the end of
        the log, if it has come meanwhile."""
        out: list[Event] = []
        while state.waiting_scans and state.phase == "driving":
            env = state.waiting_scans.pop(0)
            assert isinstance(env.body, SlamScan)
            out += self._scan(state, env, env.body)
        if state.finish_after is not None and not state.waiting_scans \
                and state.phase == "driving":
            out += self._finish(state, state.finish_after)
        return out

    # ------------------------------------------------------------ navigation

    def _command(self, state: RobotState, v: float, w: float, reason: str) -> SlamCmd:
        state.cmd = (v, w)
        return SlamCmd(v, w, reason)

    def _navigate(self, state: RobotState, now_ns: int) -> list[Event]:
        out: list[Event] = []
        while state.goal < len(state.goals):
            goal = state.goals[state.goal]
            if state.goal_started_ns < 0:
                state.goal_started_ns = now_ns
            if np.hypot(*(goal - state.pose[:2])) < 0.25:
                state.counts["reached"] += 1
                self._next_goal(state)
                continue
            if now_ns - state.goal_started_ns > state.goal_timeout_ns:
                state.counts["timed_out"] += 1
                self._next_goal(state)
                continue
            if not state.use_planner:  # tele-operated along the goals
                state.path = goal[None, :].copy()
            elif state.path is None or now_ns - state.planned_ns >= state.replan_ns:
                grid = state.global_map if state.global_map is not None else state.own_map
                path = None if grid is None else plan(grid, state.geometry, state.pose[:2], goal,
                                                      state.planner)
                state.planned_ns = now_ns
                if path is None and state.path is None:
                    out += self._unreachable(state, goal)
                    self._next_goal(state)
                    continue
                if path is not None:
                    state.path = path
            return [*out, self._follow(state)]
        return out + self._finish(state, f"{len(state.goals)} goals")

    def _finish(self, state: RobotState, detail: str) -> list[Event]:
        """Stop, publish the SLAM result (the best particle's own path) and finish."""
        if state.phase == "finished":
            return []
        state.phase = "finished"
        # A held update still open goes on as it stood.
        stamp = state.last_estimate.stamp_ns if state.last_estimate is not None else 0
        held = self._outputs(state, state.slam.step(PoseApproval(stamp))) \
            if state.slam.held else []
        return [*held, self._command(state, 0.0, 0.0, "finished"),
                SlamTrajectory(np.asarray(state.scan_ids, dtype=np.int64),
                               np.ascontiguousarray(state.slam.trajectory(), dtype=np.float64)),
                SlamFinished(state.counts["reached"], state.counts["unreachable"], detail)]

    def _next_goal(self, state: RobotState) -> None:
        state.goal += 1
        state.path = None
        state.goal_started_ns = -1

    def _unreachable(self, state: RobotState, goal: FloatArray) -> list[Event]:
        state.counts["unreachable"] += 1
        if state.mode != "jisa":
            return []
        state.requests += 1
        state.counts[f"requests:{MAP_AREA}"] += 1
        return [HelpRequest(
            request_id=f"{state.agent_id}-{state.requests}", requester=state.agent_id,
            task=MAP_AREA, sc_metric="path_found", sc_value=0.0, sc_threshold=1.0,
            no_response_strategy="hold_and_continue", timeout_ns=0, blocking=False,
            payload={"goal": [float(goal[0]), float(goal[1])],
                     "from": [round(float(v), 6) for v in state.pose]})]

    def _follow(self, state: RobotState) -> SlamCmd:
        assert state.path is not None
        path = state.path
        d = np.hypot(path[:, 0] - state.pose[0], path[:, 1] - state.pose[1])
        ahead = np.flatnonzero(d > 0.2)
        if len(ahead) == 0:
            return self._command(state, 0.0, 0.0, "at goal")
        # Drop the waypoints already passed: the first one still ahead after the
        # nearest one.
        k = int(ahead[ahead >= int(np.argmin(d))][0]) if np.any(ahead >= int(np.argmin(d))) \
            else int(ahead[-1])
        state.path = path[k:]
        to = state.path[0] - state.pose[:2]
        err = float(wrap_angle(math.atan2(to[1], to[0]) - state.pose[2]))
        w = float(np.clip(2.0 * err, -state.turn_rate, state.turn_rate))
        v = state.speed if abs(err) < 0.3 else 0.0
        return self._command(state, v, w, "goal")
