"""Collaborative SLAM sessions (paper: "JISA in Collaborative SLAM"): the world
simulator, the robot, the AR-HMD, the coordinator with the map mergers and the
simulated supervisor on the paper's arena, and the summary of a recording.

Modes: `autonomous` (the robot alone: no requests, no headset, no supervisor) and
`jisa` (pose requests on N_eff, map_area requests for unreachable goals, the headset
map builder, the supervisor's answers and map edits).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.robot.grid import GridGeometry
from bus_schema import Envelope
from bus_schema.events import Error, HelpRequest, HelpResponse, Intervention
from bus_schema.slam import SlamFinished, SlamMapDelta, SlamPose, SlamTrajectory, SlamTruth

from .scenarios import AgentPlan, Scenario

#: The shared grid of the arena: every map (robot, headset, merged, global) uses it.
ARENA_GEOMETRY = {"x0": -2.0, "y0": -2.0, "delta": 0.05, "rows": 241, "cols": 801}
#: The robot's goals in Region I, and one in Region II behind the 0.4 m exit (no
#: valid path for the robot: the map_area request).
ARENA_GOALS = ((8.5, 1.0), (9.0, 4.0), (8.0, 7.0), (20.0, 4.0), (4.0, 6.5), (1.0, 7.0),
               (0.8, 5.0), (3.5, 3.0), (6.5, 3.2), (1.5, 1.5))
#: Where the supervisor walks with the headset mapper on: around the obstacles of
#: Region I the LiDAR cannot see, and through the exit along Regions II and III.
REGION_I_TOUR = ((1.5, 0.6), (4.0, 0.6), (4.0, 3.0), (2.0, 3.0), (0.6, 2.5), (0.6, 4.8),
                 (2.2, 4.8), (3.6, 5.0), (3.8, 6.6), (6.6, 6.6), (7.6, 5.2), (9.6, 4.8),
                 (9.6, 6.8), (7.8, 6.6), (6.8, 3.6), (4.2, 3.6), (3.0, 3.0))
REGIONS_II_III_TOUR = ((9.5, 4.0), (10.5, 4.0), (16.0, 4.0), (22.0, 4.0), (27.5, 4.0),
                       (29.0, 4.0), (29.0, 1.0), (35.0, 1.0), (35.0, 4.0), (30.0, 4.0),
                       (35.0, 7.0), (29.0, 7.0), (29.0, 4.0), (22.0, 4.0), (16.0, 4.0),
                       (10.5, 4.0), (9.0, 4.0))


def geometry(g: dict[str, Any] = ARENA_GEOMETRY) -> GridGeometry:
    return GridGeometry(float(g["x0"]), float(g["y0"]), float(g["delta"]), int(g["rows"]),
                        int(g["cols"]))


#: The loop's shared grid (the loop is driven along its path by the operator).
LOOP_GEOMETRY = {"x0": -3.0, "y0": -3.0, "delta": 0.05, "rows": 821, "cols": 1121}


def slam_scenario(mode: str = "jisa", particles: int = 30, laser_range: str = "C",
                  robot: dict[str, Any] | None = None,
                  supervisor: dict[str, Any] | None = None,
                  headset: dict[str, Any] | None = None,
                  sim_seconds: float = 600.0, world: str = "arena") -> Scenario:
    """The arena (robot + headset + supervisor in `jisa` mode), or the ~170 m `loop`
    driven along its path (pose requests only: no headset, no map edits)."""
    if mode not in ("autonomous", "jisa"):
        raise ValueError(f"mode must be autonomous or jisa, not {mode!r}")
    if world not in ("arena", "loop"):
        raise ValueError(f"world must be arena or loop, not {world!r}")
    from agents.sim.world_agent import start_pose

    start = start_pose(world)
    arena = world == "arena"
    common = {"geometry": ARENA_GEOMETRY if arena else LOOP_GEOMETRY}
    goals = ARENA_GOALS
    agents = [
        AgentPlan("coordinator", "slam-coordinator", {**common, "supervisors": ["supervisor"]}),
        AgentPlan("world", "world", {"scenario": world, "laser_range": laser_range,
                                     "start": list(start), "headset": [0.6, 0.6, 0.0],
                                     "teleop": not arena}),
        AgentPlan("robot", "robot", {**common, "mode": mode, "start": list(start),
                                     "particles": particles, "laser_range": laser_range,
                                     "goals": [list(g) for g in goals] if arena else [],
                                     "teleop": not arena, **(robot or {})}),
    ]
    # The robot finishes after its last goal, or (tele-operated) when the world says
    # the path is driven; it publishes its trajectory first.
    done = [("robot", SlamFinished.KIND)]
    if mode == "jisa":
        if arena:
            agents.append(AgentPlan("arhmd", "arhmd", {**common, "scenario": world,
                                                       **(headset or {})}))
        tours = {"start": [list(p) for p in REGION_I_TOUR],
                 "map_area": [list(p) for p in REGIONS_II_III_TOUR]} if arena else {}
        agents.append(AgentPlan("supervisor", "slam-supervisor", {
            **common, "scenario": world, "tours": tours, "sa": arena,
            **(supervisor or {})}))
        done.append(("supervisor", SlamFinished.KIND))
    name = "slam" if world == "arena" else f"slam-{world}"
    return Scenario(
        name=name if mode == "jisa" else f"{name}-{mode}",
        description=f"collaborative SLAM on the {world} ({mode}): world, robot"
        + (", AR-HMD" if mode == "jisa" and arena else "")
        + (", simulated supervisor" if mode == "jisa" else "") + ", coordinator",
        agents=tuple(agents), sim_seconds=sim_seconds, tick_s=0.1, rate=0.0,
        done_when=tuple(done), summarize=lambda ev: slam_summary(ev, world))


# ------------------------------------------------------------------ summary


def _fold(events: Sequence[Envelope], source: str, layer: str, g: GridGeometry
          ) -> np.ndarray[Any, Any] | None:
    """The last grid of a layer, in the shared geometry `g`."""
    from .map_merger import paste

    grid, src = None, None
    for e in events:
        b = e.body
        if isinstance(b, SlamMapDelta) and e.source == source and b.layer == layer:
            grid = b.fold(grid)
            src = GridGeometry(b.x0, b.y0, b.delta, b.rows, b.cols)
    return None if grid is None or src is None else paste(grid, src, g)


def map_f1(grid: np.ndarray[Any, Any] | None, g: GridGeometry | None = None,
           world: str = "arena",
           truth: tuple[np.ndarray[Any, Any], GridGeometry] | None = None) -> float | None:
    """F1 of the occupied cells against the true floor plan (obstacles at every height
    and glass), 0.1 m tolerance (`agents.robot.metrics.map_scores`). `truth`: the
    world's truth grid and its geometry, when the caller has it already."""
    if grid is None:
        return None
    from agents.robot.metrics import map_scores
    from agents.sim.scenarios import scenario

    tgrid, tg = truth if truth is not None else scenario(world).world.truth_grid(0.05)
    return round(map_scores(grid, g or geometry(), tgrid, tg).f1, 4)


def slam_summary(events: list[Envelope], world: str = "arena") -> dict[str, Any]:
    from agents.robot.metrics import ate_rmse, map_scores, overlay_check, success

    poses: dict[int, tuple[float, float, float]] = {}
    truth: dict[int, tuple[float, float, float]] = {}
    requests: Counter[str] = Counter()
    decisions: Counter[str] = Counter()
    interventions: Counter[str] = Counter()
    task_of: dict[str, str] = {}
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
        elif isinstance(b, HelpRequest) and e.source != "coordinator":
            requests[b.task] += 1
            task_of[b.request_id] = b.task
            if e.source == "robot" and b.task == "pose_estimation":
                waiting = b.request_id
        elif isinstance(b, HelpResponse) and e.source == "coordinator":
            decisions[f"{task_of.get(b.request_id, '?')}:{b.decision}"] += 1
            if b.request_id == waiting:
                waiting = None
        elif isinstance(b, Intervention) and e.source == "supervisor":
            interventions[type(b.body).TYPE] += 1
        elif isinstance(b, Error):
            errors += 1
        elif isinstance(b, SlamTrajectory) and e.source == "robot":
            trajectory = b
        elif isinstance(b, SlamFinished):
            finished[e.source] = {"reached": b.reached, "unreachable": b.unreachable}

    def paired(path: dict[int, Any]) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
        ks = sorted((set(path) & set(truth)) - held)
        if not ks:
            return np.zeros((0, 3)), np.zeros((0, 3))
        return (np.array([path[k] for k in ks], dtype=np.float64),
                np.array([truth[k] for k in ks], dtype=np.float64))

    online_est, online_gt = paired(poses)
    # The SLAM result is the robot's final trajectory (the best particle's own path,
    # the one its map was built from), as in docs/slam.md; the published poses
    # (`online_*`) follow whichever particle was best at each scan.
    if trajectory is not None:
        est, gt = paired({int(k): p for k, p in zip(trajectory.scans, trajectory.poses,
                                                      strict=True)})
    else:
        est, gt = online_est, online_gt
    from agents.sim.scenarios import scenario

    g = geometry(ARENA_GEOMETRY if world == "arena" else LOOP_GEOMETRY)
    tgrid, tg = scenario(world).world.truth_grid(0.05)
    robot_map = _fold(events, "robot", "robot", g)
    global_map = _fold(events, "coordinator", "global", g)
    precision = None
    if robot_map is not None:
        precision = map_scores(robot_map, g, tgrid, tg).precision
    check = overlay_check(est, gt) if len(est) > 1 else None
    online = overlay_check(online_est, online_gt) if len(online_est) > 1 else None
    headset_map = _fold(events, "arhmd", "headset", g)
    robot_headset = None
    if robot_map is not None and headset_map is not None:
        from .map_merger import ar_merge, unknown_grid

        robot_headset = ar_merge(robot_map, headset_map, unknown_grid(g))
    answered = sum(v for k, v in decisions.items() if k.startswith("pose_estimation:"))
    edited = decisions.get("pose_estimation:edit", 0)
    return {
        "success": bool(len(est) > 1 and success(est, gt, precision)),
        "robot_map_f1": map_f1(robot_map, g, truth=(tgrid, tg)),
        "global_map_f1": map_f1(global_map, g, truth=(tgrid, tg)),
        "robot_headset_map_f1": map_f1(robot_headset, g, truth=(tgrid, tg)),
        "headset_map_f1": map_f1(headset_map, g, truth=(tgrid, tg)),
        "revisit_worst_trans_m": round(check.worst_trans_m, 4) if check else None,
        "revisit_worst_rot_deg": round(check.worst_rot_deg, 3) if check else None,
        "ate_rmse_m": round(ate_rmse(est, gt), 4) if len(est) > 1 else None,
        "judged_on": "trajectory" if trajectory is not None else "published poses",
        "online_success": bool(len(online_est) > 1
                               and success(online_est, online_gt, precision)),
        "online_ate_rmse_m": round(ate_rmse(online_est, online_gt), 4)
        if len(online_est) > 1 else None,
        "online_revisit_worst_trans_m": round(online.worst_trans_m, 4) if online else None,
        "requests": dict(requests),
        "decisions": dict(decisions),
        "pose_changed_fraction": round(edited / answered, 4) if answered else None,
        "interventions": dict(interventions),
        "errors": errors,
        "scans": len(est),
        "scans_waiting_for_pose": len(held),
        "finished": finished,
    }


# ------------------------------------------------------------------ the full session


def full_scenario(seed_specs: Any = None) -> Scenario:
    """The whole JISA session: the arena with the robot and the headset plus the puzzle
    agents, all served by one simulated supervisor through one coordinator (its queue
    decides whom the supervisor answers first), recorded to one file."""
    from .puzzle_session import DEFAULT_PUZZLES, puzzle_events, puzzle_summary

    specs = seed_specs or DEFAULT_PUZZLES
    slam = slam_scenario("jisa")
    agents = list(slam.agents)
    agents[1:1] = [AgentPlan(s.agent_id, "puzzle", {"mode": "jisa"}) for s in specs]

    def summarize(events: list[Envelope]) -> dict[str, Any]:
        return {"slam": slam_summary(events), "puzzle": puzzle_summary(events)}

    return Scenario(
        name="full", description="the arena (robot, AR-HMD) and "
        f"{len(specs)} puzzle agents, one simulated supervisor, one coordinator",
        agents=tuple(agents), sim_seconds=3600.0, tick_s=0.1, rate=0.0,
        initial_events=lambda seed: puzzle_events(specs, seed),
        done_when=(*slam.done_when, *((s.agent_id, "puzzle.solved") for s in specs)),
        summarize=summarize)


def run_slam_session(world: str, mode: str, laser: str, particles: int, seed: int,
                     sim_seconds: float = 900.0,
                     robot: dict[str, Any] | None = None) -> dict[str, Any]:
    """One SLAM session in-process (the same reducers, shells and lockstep rounds as
    `jisa launch`, without Zenoh): the summary plus simulated and wall time. `robot`:
    further robot agent config (e.g. `{"filter": {"unbiased_refine": False}}`)."""
    import time

    from .inprocess import run_in_process

    sc = slam_scenario(mode, particles=particles, laser_range=laser, world=world,
                       sim_seconds=sim_seconds, robot=robot)
    t0 = time.perf_counter()
    res = run_in_process(sc, seed)
    wall = time.perf_counter() - t0
    assert sc.summarize is not None
    return {"world": world, "mode": mode, "set": f"{laser}{particles}", "seed": seed,
            "reason": res.reason, "sim_seconds": res.sim_ns / 1e9,
            "wall_seconds": round(wall, 2), **sc.summarize(res.events)}
