"""Collaborative SLAM on a recorded log (`jisa launch --scenario slam-log --log PATH`):
the robot, the coordinator and the simulated supervisor as in the simulated sessions,
with the log world (`agents.sim.log_world`) in place of the simulator.

The launcher is the log's player: it reads the log here (the session layer does the
file I/O; no reducer opens a file), synthesises a corrected log's odometry with the
default noise model of `jisa slam run` (`agents.sim.carmen.OdometryNoise`) drawn from
the session seed, and publishes the scans as `slam.log` chunks right after
`session.start`. The log world plays them in log time; the launcher stays the one
clock source (DESIGN rule 4).

Modes: `jisa` (the robot asks for its pose when N_eff drops; the simulated supervisor
answers from the log's reference trajectory, a corrected CARMEN log's poses) and
`autonomous` (the robot alone). A log without a reference trajectory runs
autonomous, or in `jisa` mode with a person (`--supervisor console`); the simulated
supervisor has nothing to answer from and is refused. A ROS bag's topics are named
as for `jisa slam run` (`--scan-topic`, `--odom-topic`, `--truth-topic`); its
reference trajectory is the ground-truth topic, when one is named.

Pose requests on a log: the world cannot stop a recorded robot, so the robot keeps
the scans that arrive while it waits and filters them after the answer
(`world_halts: false`, `agents.robot.agent`). The supervisor's unasked pose checks are
off (`pose_check_s: 0`): a `robot.correct_pose` names no scan, and while the robot
catches up, the pose it has published lags the one it would apply the correction
to. There is no headset and no floor plan, hence no map edits and no map F1.

The summary (`recorder.slam_log_summary`) holds the JISA figures and, for comparison,
the same robot (same config and seed) re-run in autonomous mode on the recorded
scans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.sim.carmen import (
    CarmenFormatError,
    CarmenLog,
    LaserRecord,
    OdometryNoise,
    OdomRecord,
    UnreadableLog,
    build_log,
)
from agents.sim.log_world import LEAD_NS, log_chunks, uniform_angles
from bus_schema.slam import SlamFinished
from coordinator.session.plan import AgentPlan, Scenario
from recorder.slam_log_summary import slam_log_summary

#: The scenarios that need `--log`, and their mode.
LOG_SCENARIOS = {"slam-log": "jisa", "slam-log-autonomous": "autonomous"}
#: Metres of shared grid around the log's trajectory (walls seen from it lie beyond).
GRID_MARGIN_M = 10.0
DELTA_M = 0.05
#: Simulated seconds past the log's end: room for the answers still to come (a late
#: one after 30 s, a time-out after 60 s) and the robot's catching up.
END_SLACK_S = 180.0


class LogError(ValueError):
    """A log the session cannot play: one line, naming the log."""


@dataclass(frozen=True)
class ReadLog:
    """A log as read from disk, before its odometry noise (which needs the seed)."""

    path: Path
    lasers: list[LaserRecord] | None
    odoms: list[OdomRecord] | None
    bag_log: CarmenLog | None
    #: what the bag reader did that the user should know (dropped scans, a zero offset)
    notes: tuple[str, ...] = ()
    #: how a bag was read (its topics, frames and laser offset), recorded in the world's
    #: hello and the summary's `log`; None for a CARMEN log
    reading: dict[str, Any] | None = None

    def build(self, noise_seed: int, noise: OdometryNoise | None = None) -> CarmenLog:
        if self.bag_log is not None:
            return self.bag_log  # a bag's odometry is recorded: nothing to draw
        assert self.lasers is not None and self.odoms is not None
        return build_log(self.lasers, self.odoms, noise_seed=noise_seed, noise=noise)


def read_log(path: Path, scan_topic: str | None = None, odom_topic: str | None = None,
             truth_topic: str | None = None) -> ReadLog:
    """Read a CARMEN log (plain or .gz) or a ROS bag (its topics: None the defaults,
    `slam_experiment.read_bag`); LogError on anything that keeps it from playing:
    missing, a directory that is no bag, unreadable, not a log, topics for a CARMEN log,
    a bag whose scans change their beams or that holds fewer than 2 scans."""
    from agents.sim.carmen import read_records
    from agents.sim.rosbag import BAG_FORMS, RosbagError, is_rosbag

    if not path.exists():
        raise LogError(f"no such log file: {path}")
    if is_rosbag(path):
        from coordinator.session.slam_experiment import read_bag

        try:
            bag = read_bag(path, scan_topic, odom_topic, truth_topic)
        except RosbagError as exc:
            raise LogError(str(exc)) from None
        log = bag.log
        if len(log.scans) < 2:
            raise LogError(f"{path}: {len(log.scans)} scan(s) on {bag.scan_topic} within the "
                           "odometry's time span; a session needs at least 2")
        try:
            uniform_angles(log)
        except ValueError as exc:
            raise LogError(f"{path}: {exc}") from None
        return ReadLog(path, None, None, log, tuple(bag.notes), bag.reading())
    topics = [flag for flag, value in (("--scan-topic", scan_topic),
                                       ("--odom-topic", odom_topic),
                                       ("--truth-topic", truth_topic)) if value is not None]
    if topics:
        raise LogError(f"{' and '.join(topics)}: for a ROS bag, not for {path} (a CARMEN "
                       "log names no topics)")
    if path.is_dir():
        raise LogError(f"{path} is a directory; give a CARMEN log file or a ROS bag "
                       f"({BAG_FORMS})")
    try:
        lasers, odoms = read_records(path)
        read = ReadLog(path, lasers, odoms, None)
        log = read.build(0)
        uniform_angles(log)
    except CarmenFormatError as exc:
        raise LogError(str(exc)) from None
    except UnreadableLog as exc:  # a damaged or cut .gz; its message names the path too
        raise LogError(f"{path}: not a CARMEN log it can play: {exc.reason}") from None
    except (ValueError, OSError) as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise LogError(f"{path}: not a CARMEN log it can play: {text}") from None
    return read


def log_geometry(log: CarmenLog, scans: int) -> dict[str, Any]:
    """The shared grid: the trajectory's extent (the reference, else the odometry) and
    `GRID_MARGIN_M` around it, on the cell lattice of the robot's start (as `jisa slam
    run`'s own grid, which starts around the first pose)."""
    path = log.ground_truth[:scans] if log.ground_truth is not None else \
        np.array([s.odom for s in log.scans[:scans]])
    start = log.scans[0].odom
    lo = path[:, :2].min(axis=0) - GRID_MARGIN_M
    hi = path[:, :2].max(axis=0) + GRID_MARGIN_M
    below = np.ceil((start[:2] - lo) / DELTA_M)
    x0, y0 = (start[:2] - below * DELTA_M).tolist()
    cols, rows = (below + np.ceil((hi - start[:2]) / DELTA_M)).astype(int).tolist()
    return {"x0": round(x0, 9), "y0": round(y0, 9), "delta": DELTA_M, "rows": rows,
            "cols": cols}


def slam_log_scenario(mode: str, path: Path, max_scans: int | None = None,
                      particles: int = 30, simulated_supervisor: bool = True,
                      robot: dict[str, Any] | None = None,
                      supervisor: dict[str, Any] | None = None,
                      read: ReadLog | None = None,
                      noise: OdometryNoise | None = None) -> Scenario:
    """The session on the log at `path` (its first `max_scans` scans), in `mode` (`jisa`
    or `autonomous`). LogError says why the log cannot play; `simulated_supervisor`
    False (a person at the console) lets a log without a reference trajectory run in
    `jisa` mode. `read`: the log already read (`read_log`). `noise`: a corrected log's
    odometry noise model (None: `jisa slam run`'s default)."""
    if mode not in ("autonomous", "jisa"):
        raise ValueError(f"mode must be autonomous or jisa, not {mode!r}")
    if max_scans is not None and max_scans < 2:
        raise LogError(f"a session needs at least 2 scans of the log, not {max_scans}")
    read = read or read_log(path)
    log = read.build(0)
    if mode == "jisa" and simulated_supervisor and log.ground_truth is None:
        raise LogError(f"{path}: no reference trajectory (a corrected CARMEN log's poses, "
                       "or a bag's --truth-topic) for the simulated supervisor to answer "
                       "from; run slam-log-autonomous, or --supervisor console")
    scans = min(max_scans or len(log.scans), len(log.scans))
    geometry = log_geometry(log, scans)
    common = {"geometry": geometry}
    start = [float(v) for v in log.scans[0].odom]
    name = path.name
    agents = [
        AgentPlan("coordinator", "slam-coordinator", {**common, "supervisors": ["supervisor"],
                                                      "queue_policy": "cost",
                                                      "availability": True}),
        AgentPlan("world", "log-world", {"player": "launcher", "log": name,
                                         **({"reading": read.reading} if read.reading
                                            else {})}),
        AgentPlan("robot", "robot", {**common, "mode": mode, "start": start,
                                     "particles": particles, "laser_range": None,
                                     "goals": [], "teleop": True, "world_halts": False,
                                     "pose_timeout_s": 60.0, **(robot or {})}),
    ]
    if mode == "jisa":
        agents.append(AgentPlan("supervisor", "slam-supervisor", {
            **common, "floor_plan": False, "sa": False, "tours": {}, "pose_check_s": 0.0,
            "check_newest_scan": True,
            **(supervisor or {})}))
    log_s = (log.scans[scans - 1].stamp_ns - log.scans[0].stamp_ns) / 1e9
    played = read

    def events(seed: int) -> list[Any]:
        # The odometry noise of a corrected log, drawn from the session seed.
        return list(log_chunks(played.build(seed, noise), name, scans))
    return Scenario(
        name="slam-log" if mode == "jisa" else "slam-log-autonomous",
        description=f"collaborative SLAM on the log {name} ({mode}, {scans} scans, "
        f"{log_s:.0f} s): log world, robot"
        + (", simulated supervisor" if mode == "jisa" else "") + ", coordinator",
        agents=tuple(agents),
        sim_seconds=math.ceil(LEAD_NS / 1e9 + log_s + END_SLACK_S), tick_s=0.1, rate=0.0,
        initial_events=events, done_when=(("robot", SlamFinished.KIND),),
        summarize={"slam": lambda ev: slam_log_summary(ev, geometry)})


DESCRIPTIONS = {
    "slam-log": "collaborative SLAM on a recorded log (--log PATH): the robot asks for "
                "its pose, the simulated supervisor answers from the log's reference "
                "trajectory; the log plays on while it waits",
    "slam-log-autonomous": "the robot alone on a recorded log (--log PATH)",
}
