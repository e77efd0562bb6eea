"""Collaborative SLAM sessions (paper: "JISA in Collaborative SLAM"): the world
simulator, the robot, the AR-HMD, the coordinator with the map mergers and the
simulated supervisor on the paper's arena. The summary of a recording is a fold of it:
`recorder.slam_summary`.

Modes: `autonomous` (the robot alone: no requests, no headset, no supervisor) and
`jisa` (pose requests on N_eff, map_area requests for unreachable goals, the headset
map builder, the supervisor's answers and map edits).
"""

from __future__ import annotations

from typing import Any

from agents.sim.scenarios import SCENARIOS, WORLD_GEOMETRY
from bus_schema.slam import SlamFinished
from bus_schema.tasks import MAP_AREA
from coordinator.session.plan import AgentPlan, Scenario
from recorder.slam_summary import slam_summary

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


#: The worlds whose robot is driven along the scenario's path (tele-operated), not sent
#: to goals: every simulated world but the arena.
DRIVEN_WORLDS = tuple(name for name in SCENARIOS if name != "arena")
#: How a session's description names its world (a world not listed: by its name).
WORLD_TITLES = {"arena": "the paper's arena", "loop": "the ~170 m corridor loop",
                "corridors": "the long corridors of 64 x 56 m",
                "corridors-cw": "the long corridors driven clockwise",
                "offices": "the office floor of 36 rooms"}


def check_world(world: str) -> None:
    """ValueError, one line, unless a session runs on `world`: the arena or a driven
    world (every simulated world)."""
    if world not in SCENARIOS:
        raise ValueError(f"world must be arena or one of {', '.join(DRIVEN_WORLDS)}, "
                         f"not {world!r}")


def slam_scenario(mode: str = "jisa", particles: int = 30, laser_range: str = "C",
                  robot: dict[str, Any] | None = None,
                  supervisor: dict[str, Any] | None = None,
                  headset: dict[str, Any] | None = None,
                  sim_seconds: float = 600.0, world: str = "arena") -> Scenario:
    """The arena (robot + headset + supervisor in `jisa` mode), or a world driven along
    its path (`DRIVEN_WORLDS`: the ~170 m `loop`, the long `corridors` either way round,
    the `offices` floor; pose requests only: no headset, no map edits)."""
    if mode not in ("autonomous", "jisa"):
        raise ValueError(f"mode must be autonomous or jisa, not {mode!r}")
    check_world(world)
    from agents.sim.world_agent import start_pose

    start = start_pose(world)
    arena = world == "arena"
    common = {"geometry": WORLD_GEOMETRY[world]}
    goals = ARENA_GOALS
    agents = [
        AgentPlan("coordinator", "slam-coordinator", {**common, "supervisors": ["supervisor"],
                                                      "queue_policy": "cost",
                                                      "availability": True}),
        AgentPlan("world", "world", {"scenario": world, "laser_range": laser_range,
                                     "start": list(start), "headset": [0.6, 0.6, 0.0],
                                     "teleop": not arena}),
        AgentPlan("robot", "robot", {**common, "mode": mode, "start": list(start),
                                     "particles": particles, "laser_range": laser_range,
                                     "goals": [list(g) for g in goals] if arena else [],
                                     "teleop": not arena, "pose_timeout_s": 60.0,
                                     **(robot or {})}),
    ]
    # The robot finishes after its last goal, or (tele-operated) when the world says
    # the path is driven; it publishes its trajectory first.
    done = [("robot", SlamFinished.KIND)]
    if mode == "jisa":
        if arena:
            agents.append(AgentPlan("arhmd", "arhmd", {**common, "scenario": world,
                                                       **(headset or {})}))
        tours = {"start": [list(p) for p in REGION_I_TOUR],
                 MAP_AREA: [list(p) for p in REGIONS_II_III_TOUR]} if arena else {}
        agents.append(AgentPlan("supervisor", "slam-supervisor", {
            **common, "scenario": world, "tours": tours, "sa": arena,
            **(supervisor or {})}))
        done.append(("supervisor", SlamFinished.KIND))
    name = "slam" if world == "arena" else f"slam-{world}"
    return Scenario(
        name=name if mode == "jisa" else f"{name}-{mode}",
        description=f"collaborative SLAM on {WORLD_TITLES.get(world, world)} ({mode}): "
        "world, robot"
        + (", AR-HMD" if mode == "jisa" and arena else "")
        + (", simulated supervisor" if mode == "jisa" else "") + ", coordinator",
        agents=tuple(agents), sim_seconds=sim_seconds, tick_s=0.1, rate=0.0,
        done_when=tuple(done), summarize={"slam": lambda ev: slam_summary(ev, world)})
