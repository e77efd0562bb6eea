"""The simulated supervisor for collaborative SLAM: a person who knows the true floor
plan, carries the headset, answers the robot's and the headset's requests after a
latency, and edits the global map from what it sees. It also serves puzzle agents: any
other request or event goes to the puzzle supervisor (`agents.supervisor.sim`), so one
supervisor can serve a mixed session. Like that one it judges the requesting agent's own
`help.request` of each offer (the coordinator offers by reference).

Behaviour (config keys, defaults), all in simulated time and seeded:
- latency: `latency_min_s` (0.5) + Exp(`latency_mean_s` (2.0) - min) after the offer;
  `no_response_p` (0.05): the chance of not noticing a request; since the robot's and
  the headset's requests wait for their answer, an unnoticed one is answered
  `late_s` (30) later instead.
- pose requests: approve when the estimate is within `approve_tol_m` (0.1) and
  `approve_tol_deg` (2) of the reference pose, else `edit` with the reference pose plus
  Gaussian error `correction_error_m` (0.05) / `correction_error_deg` (1.0). The
  reference (`judge`): `truth` (default), the true pose; `map`, the pose at which the
  scan fits the robot's map there, as a person comparing them on the screen judges
  (`_reference`; measured worse on the loop, see docs/slam-jisa.md); `aligned`, the
  reference pose in the frame the robot's estimates so far fit best (`_aligned`: the
  error the aligned ATE counts, not the slow drift of the whole map frame; measured on
  a real log, docs/results/slam-jisa-real-log.md).
- relocalisation requests: pause the walk, answer `edit` with the headset's pose,
  then walk on.
- map_area requests: answer `approve` at once (the robot has moved on), then walk the
  configured `tours.map_area` route with the headset mapper on. At the start it
  walks `tours.start` (around the obstacles the LiDAR cannot see) with the mapper on.
  When no walk is left it switches the mapper off.
- SA edits: every `sa_interval_s` (3.0) it compares the global map with the truth
  within `sa_radius_m` (4.0) of where it stands, and sets at most `sa_max_cells` (100)
  wrong cells per edit: true obstacle cells with no occupied cell within 0.1 m
  (`map.set_cells` occupied: low and high obstacles, glass) and occupied cells farther
  than 0.15 m from any obstacle (`map.set_cells` free). `sa` (true) switches this off.
- unasked pose corrections (SA): every `pose_check_s` (10; 0: off) it compares the
  robot's estimate with the truth and, when it is off by more than `pose_check_tol_m`
  (0.2) or `pose_check_tol_deg` (2), corrects it (`robot.correct_pose`, true pose plus
  the correction error). Measured on the loop's grid with the correction rule of
  before the held pose update: 19/27 successes with it, 16/27 without
  (docs/slam-jisa.md); it did not fire on the arena (seeds 0-2). With `judge: aligned`
  the check judges in the robot's best-fit frame too. `check_newest_scan` (false): check
  only an estimate of the newest scan it knows the reference of. On a recorded log the
  robot publishes the poses of the scans it kept while waiting late, all at once, and a
  correction (which names no scan) applies where the robot is, at its newest scan.
- it publishes `slam.finished` once the robot is finished, its walks are done, nothing
  is pending, and its last look found nothing to edit.
"""

from __future__ import annotations

import hashlib
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from agents.grid.geometry import GridGeometry, geometry_of
from agents.robot.metrics import align_se2
from agents.robot.motion_model import compose, relative_motion
from agents.sim.scenarios import scenario
from bus_schema import Envelope, Event, key_expr
from bus_schema.events import (
    COORDINATOR,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
    OriginalRequests,
    TimerFired,
    TimerSet,
    rejection,
)
from bus_schema.interventions import CorrectPose, HeadsetMapper, SetCells
from bus_schema.slam import SlamFinished, SlamMapDelta, SlamPose, SlamTruth, SlamWalk
from bus_schema.tasks import HMD_RELOCALIZE, MAP_AREA, SLAM_TASKS

from .sim import SimSupervisor, SimSupervisorState, request_to_judge

#: Where the supervisor's answers come from (module docstring, ``judge``).
JUDGES = ("truth", "map", "aligned")
#: The keys of the supervisor's behaviour a session may set (module docstring;
#: ``jisa launch --sim-supervisor``, the benchmarks' ``--supervisor``).
BEHAVIOUR_KEYS = ("latency_min_s", "latency_mean_s", "no_response_p", "late_s",
                  "approve_tol_m", "approve_tol_deg", "correction_error_m",
                  "correction_error_deg", "judge", "check_newest_scan", "sa", "sa_interval_s",
                  "sa_radius_m", "sa_max_cells", "pose_check_s", "pose_check_tol_m",
                  "pose_check_tol_deg", "revisit_m", "recent_scans")


def _judge(value: Any) -> str:
    """The ``judge`` config value; ValueError, one line, for any other."""
    if value not in JUDGES:
        raise ValueError(f"judge must be one of {', '.join(JUDGES)}, not {value!r}")
    return str(value)


#: ``BEHAVIOUR_KEYS`` that are switches; ``no_response_p`` is a probability, the counts
#: are whole numbers, every other key a number >= 0.
_SWITCHES = ("check_newest_scan", "sa")
_COUNTS = ("sa_max_cells", "recent_scans")


def check_behaviour(config: Mapping[str, Any]) -> dict[str, Any]:
    """``config`` (keys of ``BEHAVIOUR_KEYS``) as given, once each value is checked for
    its kind and range: ValueError, one line, before any session starts rather than in
    one."""
    for key, value in config.items():
        if key == "judge":
            _judge(value)
        elif key in _SWITCHES:
            if not isinstance(value, bool):
                raise ValueError(f"{key} must be true or false, not {value!r}")
        elif isinstance(value, bool) or not isinstance(value, int | float) or value < 0 \
                or (key in _COUNTS and not isinstance(value, int)):
            kind = "a whole number" if key in _COUNTS else "a number"
            raise ValueError(f"{key} must be {kind} >= 0, not {value!r}")
        elif key == "no_response_p" and value > 1:
            raise ValueError(f"no_response_p is a probability (0-1), not {value!r}")
    return dict(config)


#: Estimates the `aligned` judgement needs before it aligns (fewer: the reference).
ALIGN_MIN_POSES = 10
FloatArray = NDArray[np.float64]


def truth_cells(config: Mapping[str, Any], g: GridGeometry) -> NDArray[np.bool_]:
    """The true floor plan (every obstacle face, every height, glass) in grid `g`; none
    (no cell known occupied) with `floor_plan: false`, on a recorded log, where the
    supervisor knows the trajectory and not the building (it then makes no map edits:
    `sa: false`)."""
    if not config.get("floor_plan", True):
        return np.zeros((g.rows, g.cols), dtype=np.bool_)
    return scenario(str(config.get("scenario", "arena"))).world.faces_in(g)


@dataclass
class SlamSupervisorState:
    agent_id: str
    puzzle: SimSupervisorState
    rng: np.random.Generator
    geometry: GridGeometry
    truth: NDArray[np.bool_]
    truth_dist: NDArray[np.float64]
    latency_mean_ns: float
    latency_min_ns: int
    no_response_p: float
    late_ns: int
    approve_tol_m: float
    approve_tol_rad: float
    corr_m: float
    corr_rad: float
    sa: bool
    sa_interval_ns: int
    sa_radius: float
    sa_max_cells: int
    tours: dict[str, FloatArray]
    pose_check_ns: int
    pose_check_m: float
    pose_check_rad: float
    next_pose_check_ns: int = 0
    judge: str = "truth"
    check_newest_scan: bool = False
    revisit_m: float = 2.0
    recent_scans: int = 25
    truth_by_scan: dict[int, FloatArray] = field(default_factory=dict)
    history: list[tuple[float, ...]] = field(default_factory=list)
    robot: FloatArray | None = None
    headset: FloatArray | None = None
    global_map: NDArray[np.int8] | None = None
    started: bool = False
    walk_queue: list[tuple[FloatArray, str | None]] = field(default_factory=list)
    walking: tuple[FloatArray, str | None] | None = None
    paused_for: str | None = None
    planned: dict[str, HelpResponse] = field(default_factory=dict)
    originals: OriginalRequests = field(default_factory=OriginalRequests)
    """The robot's and the headset's own requests not yet offered."""
    map_area_done: bool = False
    next_sa_ns: int = 0
    clean_looks: int = 0
    robot_finished: bool = False
    finished: bool = False
    interventions: int = 0
    counts: Counter[str] = field(default_factory=Counter)


class SlamSupervisor:
    kind = "slam-supervisor"
    wants_clock = False

    def __init__(self) -> None:
        self.puzzle = SimSupervisor()

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> SlamSupervisorState:
        g = geometry_of(config)
        truth = truth_cells(config, g)
        mean = float(config.get("latency_mean_s", 2.0))
        low = float(config.get("latency_min_s", 0.5))
        tours = {k: np.asarray(v, dtype=np.float64).reshape(-1, 2)
                 for k, v in dict(config.get("tours", {})).items()}
        return SlamSupervisorState(
            agent_id=agent_id, puzzle=self.puzzle.init(agent_id, config, seed ^ 0x5A5A),
            rng=np.random.default_rng(seed), geometry=g, truth=truth,
            truth_dist=ndimage.distance_transform_edt(~truth) * g.delta,
            latency_mean_ns=max(mean - low, 0.0) * 1e9, latency_min_ns=int(low * 1e9),
            no_response_p=float(config.get("no_response_p", 0.05)),
            late_ns=int(float(config.get("late_s", 30.0)) * 1e9),
            approve_tol_m=float(config.get("approve_tol_m", 0.1)),
            approve_tol_rad=math.radians(float(config.get("approve_tol_deg", 2.0))),
            corr_m=float(config.get("correction_error_m", 0.05)),
            corr_rad=math.radians(float(config.get("correction_error_deg", 1.0))),
            sa=bool(config.get("sa", True)),
            sa_interval_ns=int(float(config.get("sa_interval_s", 3.0)) * 1e9),
            sa_radius=float(config.get("sa_radius_m", 4.0)),
            sa_max_cells=int(config.get("sa_max_cells", 100)), tours=tours,
            pose_check_ns=int(float(config.get("pose_check_s", 10.0)) * 1e9),
            pose_check_m=float(config.get("pose_check_tol_m", 0.2)),
            pose_check_rad=math.radians(float(config.get("pose_check_tol_deg", 2.0))),
            judge=_judge(config.get("judge", "truth")),
            check_newest_scan=bool(config.get("check_newest_scan", False)),
            revisit_m=float(config.get("revisit_m", 2.0)),
            recent_scans=int(config.get("recent_scans", 25)))

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return (*self.puzzle.subscriptions(session, agent_id, config),
                key_expr(session, "*", SlamTruth.STREAM),
                key_expr(session, "*", SlamPose.STREAM),
                key_expr(session, COORDINATOR, SlamMapDelta.STREAM),
                key_expr(session, "*", SlamFinished.STREAM))

    def digest(self, state: SlamSupervisorState) -> str:
        text = repr((sorted(state.planned), sorted(state.originals.requests),
                     state.interventions, sorted(state.counts.items()),
                     state.rng.bit_generator.state["state"], self.puzzle.digest(state.puzzle)))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # ------------------------------------------------------------ dispatch

    def step(self, state: SlamSupervisorState, env: Envelope
             ) -> tuple[SlamSupervisorState, Sequence[Event]]:
        b = env.body
        if isinstance(b, SlamTruth):
            state.robot = np.asarray(b.robot, dtype=np.float64)
            state.headset = np.asarray(b.headset, dtype=np.float64)
            state.truth_by_scan[b.scan] = state.robot
            state.truth_by_scan.pop(b.scan - 100, None)
            return state, self._look(state, env.stamp_ns)
        if isinstance(b, SlamPose):
            return state, self._check_pose(state, env, b)
        if isinstance(b, SlamMapDelta):
            if b.layer == "global" and env.source == COORDINATOR:
                try:
                    state.global_map = b.fold(state.global_map)
                except ValueError as exc:  # left as it was: the fold checks first
                    return state, [rejection(env, f"global map delta {b.seq}: {exc}",
                                             error_type="MapError")]
            return state, ()
        if isinstance(b, SlamFinished):
            if env.source != state.agent_id:
                state.robot_finished = True
            return state, ()
        if isinstance(b, HelpRequest) and b.task in SLAM_TASKS:
            got = request_to_judge(state.originals, state.counts, env)
            return state, (self._offered(state, env, got) if isinstance(got, HelpRequest)
                           else got)
        if isinstance(b, HelpTimeout) and b.request_id in state.planned:
            state.planned.pop(b.request_id, None)
            return state, ()
        if isinstance(b, TimerFired) and b.timer_id.startswith("slam-answer:"):
            return state, self._answer(state, b.timer_id[len("slam-answer:"):])
        state.puzzle, out = self.puzzle.step(state.puzzle, env)
        return state, out

    # ------------------------------------------------------------ SC: answering

    def _latency(self, state: SlamSupervisorState) -> int:
        lat = state.latency_min_ns + (int(state.rng.exponential(state.latency_mean_ns))
                                      if state.latency_mean_ns > 0 else 0)
        if state.rng.random() < state.no_response_p:
            state.counts["noticed_late"] += 1
            lat += state.late_ns
        return lat

    def _offered(self, state: SlamSupervisorState, env: Envelope, req: HelpRequest
                 ) -> list[Event]:
        rid = req.request_id
        if rid in state.planned:
            return []
        if req.task == MAP_AREA:
            state.counts[MAP_AREA] += 1
            if state.map_area_done or MAP_AREA not in state.tours:
                return [HelpResponse(rid, "approve", state.agent_id)]
            # Acknowledge at once (the robot has moved on: hold_and_continue), then walk.
            state.map_area_done = True
            state.walk_queue.append((state.tours[MAP_AREA], None))
            return [HelpResponse(rid, "approve", state.agent_id), *self._walk_next(state)]
        out: list[Event] = []
        if req.task == HMD_RELOCALIZE:
            state.paused_for = rid
            out.append(SlamWalk(np.zeros((0, 2)), paused=True))
            state.planned[rid] = HelpResponse(rid, "edit", state.agent_id)  # filled at answer
        else:
            state.planned[rid] = self._judge_pose(state, req)
        return [*out, TimerSet(f"slam-answer:{rid}", env.stamp_ns + self._latency(state),
                               "answer")]

    def _reference(self, state: SlamSupervisorState, scan: int) -> FloatArray | None:
        """Where the robot is in the frame of its map (`judge: map`): a person
        comparing the scan with the map on the screen sees the pose at which the scan
        fits the map there, not the world's coordinates. That is the estimate of the
        first visit to this place (within `revisit_m`, at least 50 scans back) moved by
        the true motion since; with no earlier visit, the same from the estimate of
        `recent_scans` scans ago (the part of the map built just before)."""
        truth = state.truth_by_scan.get(scan, state.robot)
        if truth is None or not state.history:
            return truth
        h = np.asarray(state.history, dtype=np.float64)  # scan, truth (3), estimate (3)
        old = h[h[:, 0] <= scan - 50]
        near = old[np.hypot(old[:, 1] - truth[0], old[:, 2] - truth[1]) <= state.revisit_m]
        if len(near):
            ref = near[0]
        else:
            recent = h[h[:, 0] <= scan - state.recent_scans]
            if not len(recent):
                return truth
            ref = recent[-1]
        return np.asarray(compose(ref[4:7], relative_motion(ref[1:4], truth)))

    @staticmethod
    def _aligned(state: SlamSupervisorState, scan: int) -> FloatArray | None:
        """The reference pose at `scan` in the robot's frame (`judge: aligned`): the
        rigid transform that best lays the robot's estimates so far onto the reference
        (`align_se2`, as the ATE aligns), undone on the reference pose. Judged so, an
        estimate off only by the drift of the whole frame is right: what the supervisor
        changes is where the robot stands in its own map. The reference itself until
        `ALIGN_MIN_POSES` estimates are in."""
        truth = state.truth_by_scan.get(scan, state.robot)
        if truth is None or len(state.history) < ALIGN_MIN_POSES:
            return truth
        h = np.asarray(state.history, dtype=np.float64)  # scan, truth (3), estimate (3)
        r, t = align_se2(h[:, 4:7], h[:, 1:4])
        xy = r.T @ (np.asarray(truth[:2]) - t)
        return np.array([xy[0], xy[1], truth[2] - math.atan2(r[1, 0], r[0, 0])])

    def _judge_pose(self, state: SlamSupervisorState, req: HelpRequest) -> HelpResponse:
        rid = req.request_id
        if state.robot is None:
            return HelpResponse(rid, "approve", state.agent_id)
        scan = int(req.payload.get("scan", -1))
        target = self._reference(state, scan) if state.judge == "map" else \
            self._aligned(state, scan) if state.judge == "aligned" else \
            state.truth_by_scan.get(scan, state.robot)
        assert target is not None
        est = np.asarray(req.payload.get("pose", (0.0, 0.0, 0.0)), dtype=np.float64)
        err_xy = float(np.hypot(*(est[:2] - target[:2])))
        err_th = abs(float((est[2] - target[2] + np.pi) % (2 * np.pi) - np.pi))
        if err_xy <= state.approve_tol_m and err_th <= state.approve_tol_rad:
            state.counts["pose_approve"] += 1
            return HelpResponse(rid, "approve", state.agent_id)
        state.counts["pose_edit"] += 1
        n = state.rng.standard_normal(3)
        x, y = target[:2] + n[:2] * state.corr_m
        th = target[2] + n[2] * state.corr_rad
        return HelpResponse(rid, "edit", state.agent_id,
                            edit={"x": round(float(x), 4), "y": round(float(y), 4),
                                  "theta": round(float(th), 5)})

    def _check_pose(self, state: SlamSupervisorState, env: Envelope, est: SlamPose
                    ) -> list[Event]:
        truth = state.truth_by_scan.get(est.scan)
        if truth is not None and not est.corrected:
            state.history.append((float(est.scan), *map(float, truth), *map(float, est.pose)))
        if state.pose_check_ns <= 0 or truth is None or env.stamp_ns < state.next_pose_check_ns:
            return []
        if state.check_newest_scan and est.scan != max(state.truth_by_scan):
            return []  # a late pose: the robot is further on than this estimate
        if state.judge == "aligned":
            truth = self._aligned(state, est.scan)
            assert truth is not None
        state.next_pose_check_ns = env.stamp_ns + state.pose_check_ns
        p = np.asarray(est.pose, dtype=np.float64)
        err_th = abs(float((p[2] - truth[2] + np.pi) % (2 * np.pi) - np.pi))
        if np.hypot(*(p[:2] - truth[:2])) <= state.pose_check_m and \
                err_th <= state.pose_check_rad:
            return []
        n = state.rng.standard_normal(3)
        state.counts["unasked_pose_corrections"] += 1
        return [self._iv(state, env.source, CorrectPose(
            round(float(truth[0] + n[0] * state.corr_m), 4),
            round(float(truth[1] + n[1] * state.corr_m), 4),
            round(float(truth[2] + n[2] * state.corr_rad), 5)))]

    def _answer(self, state: SlamSupervisorState, rid: str) -> list[Event]:
        resp = state.planned.pop(rid, None)
        if resp is None:
            return []
        out: list[Event] = []
        if rid == state.paused_for:
            state.paused_for = None
            pose = state.headset if state.headset is not None else np.zeros(3)
            resp = HelpResponse(rid, "edit", state.agent_id,
                                edit={"x": round(float(pose[0]), 4), "y": round(float(pose[1]), 4),
                                      "theta": round(float(pose[2]), 5)})
            state.counts["relocalized"] += 1
            out.append(SlamWalk(np.zeros((0, 2)), paused=False))
        return [resp, *out]

    # ------------------------------------------------------------ walking and looking

    def _iv(self, state: SlamSupervisorState, target: str, body: Any) -> Intervention:
        state.interventions += 1
        return Intervention(f"{state.agent_id}-iv{state.interventions}", target, body,
                            state.agent_id)

    def _walk_next(self, state: SlamSupervisorState) -> list[Event]:
        if state.walking is not None or not state.walk_queue:
            return []
        state.walking = state.walk_queue.pop(0)
        return [self._iv(state, "arhmd", HeadsetMapper(True)),
                SlamWalk(state.walking[0].astype(np.float64))]

    def _look(self, state: SlamSupervisorState, now_ns: int) -> list[Event]:
        out: list[Event] = []
        if not state.started:
            state.started = True
            if "start" in state.tours:
                state.walk_queue.insert(0, (state.tours["start"], None))
            out += self._walk_next(state)
        assert state.headset is not None
        if state.walking is not None and \
                np.hypot(*(state.walking[0][-1] - state.headset[:2])) < 1e-6:
            rid = state.walking[1]
            state.walking = None
            state.clean_looks = 0
            if rid is not None:
                out.append(HelpResponse(rid, "approve", state.agent_id))
            out += self._walk_next(state)
            if state.walking is None:  # nothing left to walk: switch the builder off
                out.append(self._iv(state, "arhmd", HeadsetMapper(False)))
        if now_ns >= state.next_sa_ns and state.global_map is not None:
            state.next_sa_ns = now_ns + state.sa_interval_ns
            edits = self._edits(state) if state.sa else []
            state.clean_looks = 0 if edits else state.clean_looks + 1
            out += edits
        if not state.finished and state.robot_finished and state.walking is None and \
                not state.walk_queue and not state.planned and state.clean_looks >= 2:
            state.finished = True
            out.append(SlamFinished(detail=f"{state.interventions} interventions"))
        return out

    def _edits(self, state: SlamSupervisorState) -> list[Event]:
        g, m = state.geometry, state.global_map
        assert m is not None and state.headset is not None
        xs, ys = g.cell_centers()
        near = ((xs[None, :] - state.headset[0]) ** 2 + (ys[:, None] - state.headset[1]) ** 2
                <= state.sa_radius ** 2)
        occ = m == 100
        covered = ndimage.binary_dilation(occ, iterations=2)
        missing = state.truth & ~covered & near
        spurious = occ & (state.truth_dist > 0.15) & near
        out: list[Event] = []
        for mask, occupied in ((missing, True), (spurious, False)):
            rc = np.argwhere(mask)[: state.sa_max_cells].astype(np.int32)
            if len(rc):
                state.counts["cells_set_occupied" if occupied else "cells_set_free"] += len(rc)
                out.append(self._iv(state, COORDINATOR, SetCells(rc, occupied)))
        return out
