"""The summary of a SLAM session's recording: success, ATE, map F1 of the robot, headset
and global maps against the true floor plan, requests and interventions (what
`summary.json` reports). A pure fold of the recorded events."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.grid.geometry import GridGeometry, paste, unknown_grid
from agents.robot.metrics import (
    MapScores,
    anchored_rmse,
    ate_rmse,
    map_scores,
    overlay_check,
    success,
)
from agents.sim.scenarios import scenario, shared_geometry
from bus_schema import Envelope
from bus_schema.events import Error, HelpRequest, HelpResponse, HelpTimeout, Intervention
from bus_schema.slam import SlamFinished, SlamMapDelta, SlamPose, SlamTrajectory, SlamTruth
from bus_schema.tasks import POSE_ESTIMATION
from coordinator.map_merger import ar_merge
from recorder.availability import availability_summary
from recorder.request_waits import request_lives, supervisor_busy_s, wait_table

#: The agents whose requests are the SLAM session's (the robot and the headset).
SLAM_AGENTS = ("robot", "arhmd")


def _fold(events: Sequence[Envelope], source: str, layer: str, g: GridGeometry
          ) -> np.ndarray[Any, Any] | None:
    """The last grid of a layer, in the shared geometry `g`."""

    grid, src = None, None
    for e in events:
        b = e.body
        if isinstance(b, SlamMapDelta) and e.source == source and b.layer == layer:
            grid = b.fold(grid)
            src = GridGeometry(b.x0, b.y0, b.delta, b.rows, b.cols)
    return None if grid is None or src is None else paste(grid, src, g)


def paired_with_truth(path: dict[int, Any], truth: dict[int, Any],
                      left_out: set[int] | frozenset[int] = frozenset(),
                      ) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
    """The estimates of `path` and the reference poses of `truth` at the scans both have
    (but `left_out`), in scan order: two (K, 3) arrays for the ATE and the revisit test."""
    ks = sorted((set(path) & set(truth)) - left_out)
    if not ks:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return (np.array([path[k] for k in ks], dtype=np.float64),
            np.array([truth[k] for k in ks], dtype=np.float64))


def slam_summary(events: list[Envelope], world: str = "arena",
                 geometry: GridGeometry | None = None) -> dict[str, Any]:
    """The figures of a SLAM session on `world` (`arena`, `loop`, or `log`: a recorded
    log, whose shared grid is `geometry` and which has no floor plan, so its map F1
    figures are None)."""

    poses: dict[int, tuple[float, float, float]] = {}
    truth: dict[int, tuple[float, float, float]] = {}
    requests: Counter[str] = Counter()
    decisions: Counter[str] = Counter()
    interventions: Counter[str] = Counter()
    # The SLAM agents' requests, learned from the whole recording first (an answer may
    # be recorded before its request: `recorder.request_waits`).
    task_of = {rid: life.task for rid, life in request_lives(events).items()
               if life.requester in SLAM_AGENTS}
    errors = 0
    finished: dict[str, dict[str, Any]] = {}
    trajectory: SlamTrajectory | None = None
    # While a pose request is open the robot stands still with the estimate it has
    # itself flagged as doubtful (and maps nothing): those scans are not scored.
    waiting: str | None = None
    held: set[int] = set()
    for e in events:
        b = e.body
        if isinstance(b, SlamPose) and e.source == "robot":
            if waiting is None or b.corrected:
                poses[b.scan] = b.pose
                held.discard(b.scan)
            else:
                held.add(b.scan)
        elif isinstance(b, SlamTruth):
            truth[b.scan] = b.robot
        elif isinstance(b, HelpRequest) and e.source in SLAM_AGENTS:
            # The SLAM agents' own requests (a full session's puzzles ask too).
            requests[b.task] += 1
            if e.source == "robot" and b.task == POSE_ESTIMATION:
                waiting = b.request_id
        elif isinstance(b, HelpResponse) and e.source == "coordinator" and \
                b.request_id in task_of:
            decisions[f"{task_of[b.request_id]}:{b.decision}"] += 1
            if b.request_id == waiting:
                waiting = None
        elif isinstance(b, HelpTimeout) and e.source == "coordinator" and \
                b.outcome != "rerequest" and b.request_id == waiting:
            waiting = None  # closed without an answer: the robot went on alone
        elif isinstance(b, Intervention) and e.source == "supervisor":
            interventions[type(b.body).TYPE] += 1
        elif isinstance(b, Error):
            errors += 1
        elif isinstance(b, SlamTrajectory) and e.source == "robot":
            trajectory = b
        elif isinstance(b, SlamFinished):
            finished[e.source] = {"reached": b.reached, "unreachable": b.unreachable}

    online_est, online_gt = paired_with_truth(poses, truth, held)
    # The SLAM result is the robot's final trajectory (the best particle's own path,
    # the one its map was built from), as in docs/slam.md; the published poses
    # (`online_*`) follow whichever particle was best at each scan.
    if trajectory is not None:
        est, gt = paired_with_truth({int(k): p for k, p in zip(trajectory.scans,
                                                               trajectory.poses, strict=True)},
                                    truth, held)
    else:
        est, gt = online_est, online_gt
    g = geometry or shared_geometry(world)
    plan = None if world == "log" else scenario(world).world.truth_grid(0.05)
    robot_map = _fold(events, "robot", "robot", g)
    global_map = _fold(events, "coordinator", "global", g)

    def scores(grid: np.ndarray[Any, Any] | None) -> MapScores | None:
        return None if plan is None or grid is None else map_scores(grid, g, *plan)

    def f1(s: MapScores | None, mapped: bool = False) -> float | None:
        return None if s is None else round(s.f1_mapped if mapped else s.f1, 4)

    robot_scores, global_scores = scores(robot_map), scores(global_map)
    precision = robot_scores.precision if robot_scores is not None else None

    check = overlay_check(est, gt) if len(est) > 1 else None
    online = overlay_check(online_est, online_gt) if len(online_est) > 1 else None
    headset_map = _fold(events, "arhmd", "headset", g)
    robot_headset = None
    if robot_map is not None and headset_map is not None:
        robot_headset = ar_merge(robot_map, headset_map, unknown_grid(g))
    # The supervisor's time for the SLAM agents, per minute of mapping (first to last
    # scan the robot published a pose for).
    busy = supervisor_busy_s(events, SLAM_AGENTS)
    stamps = [e.stamp_ns for e in events if isinstance(e.body, SlamPose) and e.source == "robot"]
    mapped_s = (max(stamps) - min(stamps)) / 1e9 if stamps else 0.0
    answered = sum(v for k, v in decisions.items() if k.startswith(f"{POSE_ESTIMATION}:"))
    edited = decisions.get(f"{POSE_ESTIMATION}:edit", 0)
    return {
        # A run the robot did not finish (its session interrupted, or out of time) is no
        # success, whatever its poses so far: its map is not complete.
        "success": bool(len(est) > 1 and "robot" in finished
                        and success(est, gt, precision)),
        "robot_finished": "robot" in finished,
        "robot_map_f1": f1(robot_scores),
        "global_map_f1": f1(global_scores),
        # Against the walls of the area the map covers only (`metrics.map_scores`): a
        # robot driven round one loop of a building is not asked for rooms it never saw.
        "robot_map_f1_mapped": f1(robot_scores, mapped=True),
        "global_map_f1_mapped": f1(global_scores, mapped=True),
        "robot_headset_map_f1": f1(scores(robot_headset)),
        "headset_map_f1": f1(scores(headset_map)),
        "revisits": check.revisits if check else 0,
        # None, not 0, where the path revisits nothing: there is nothing to compare
        "revisit_worst_trans_m": round(check.worst_trans_m, 4)
        if check and check.revisits else None,
        "revisit_worst_rot_deg": round(check.worst_rot_deg, 3)
        if check and check.revisits else None,
        "ate_rmse_m": round(ate_rmse(est, gt), 4) if len(est) > 1 else None,
        # The same trajectory in the world's frame (anchored at its first pose, not fitted):
        # what the supervisor's corrections pull toward (metrics.anchored_rmse).
        "anchored_rmse_m": round(anchored_rmse(est, gt), 4) if len(est) > 1 else None,
        "judged_on": "trajectory" if trajectory is not None else "published poses",
        "online_success": bool(len(online_est) > 1
                               and success(online_est, online_gt, precision)),
        "online_ate_rmse_m": round(ate_rmse(online_est, online_gt), 4)
        if len(online_est) > 1 else None,
        "online_revisit_worst_trans_m": round(online.worst_trans_m, 4)
        if online and online.revisits else None,
        "requests": dict(requests),
        "decisions": dict(decisions),
        "pose_changed_fraction": round(edited / answered, 4) if answered else None,
        "interventions": dict(interventions),
        "request_waits": wait_table(events, SLAM_AGENTS),
        "supervisor_busy_s": round(busy, 3),
        "supervisor_busy_s_per_mapping_min": round(busy / (mapped_s / 60), 3)
        if mapped_s > 0 else None,
        "supervisor_availability": availability_summary(events),
        "errors": errors,
        "scans": len(est),
        "scans_waiting_for_pose": len(held),
        "finished": finished,
    }
