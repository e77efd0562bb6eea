"""The summary of a SLAM session on a recorded log: the session's own figures
(`recorder.slam_summary`, with no floor plan) and, for comparison, the autonomous
robot on the same log and seeds.

The comparison is computed here, not by a second session: the robot's reducer is
rebuilt from its recorded `agent.hello` (the same config and seed) in `autonomous`
mode and fed the world's recorded scans in their order, then the world's end of the
log. That is what a `slam-log-autonomous` session with the same seed would compute
(the log world plays the same scans whatever the robot does, and an autonomous robot
reads nothing else that changes its filter), without a second launch, and so every
JISA summary carries its own baseline on exactly its scans and odometry noise. A test
checks the two agree."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from agents.grid.geometry import GridGeometry, geometry_of
from agents.robot.agent import RobotAgent
from agents.robot.metrics import anchored_rmse, ate_rmse, overlay_check, success
from bus_schema import Envelope
from bus_schema.events import AgentHello
from bus_schema.slam import SlamFinished, SlamLog, SlamPose, SlamScan, SlamTrajectory, SlamTruth
from recorder.slam_summary import paired_with_truth, slam_summary


def _hello(events: Sequence[Envelope], source: str = "robot") -> AgentHello | None:
    for e in events:
        if isinstance(e.body, AgentHello) and e.source == source:
            return e.body
    return None


def autonomous_rerun(events: Sequence[Envelope]) -> dict[str, Any] | None:
    """The robot of the recording re-run alone (`autonomous`) on the world's recorded
    scans: its trajectory's ATE and revisit test against the log's reference, or None
    without a robot hello, scans or reference."""
    hello = _hello(events)
    truth = {e.body.scan: e.body.robot for e in events if isinstance(e.body, SlamTruth)}
    world = [e for e in events if e.source == "world"
             and isinstance(e.body, SlamScan | SlamFinished)]
    if hello is None or not truth or not world or not isinstance(hello.config, dict):
        return None
    world.sort(key=lambda e: e.seq)  # the world's own order (the recording's may differ)
    agent = RobotAgent()
    state = agent.init("robot", {**hello.config, "mode": "autonomous"}, hello.seed)
    trajectory: SlamTrajectory | None = None
    online: dict[int, Any] = {}
    for env in world:
        state, outs = agent.step(state, env)
        for o in outs:
            if isinstance(o, SlamPose):
                online[o.scan] = o.pose
            elif isinstance(o, SlamTrajectory):
                trajectory = o
    if trajectory is None:
        return None
    est, gt = paired_with_truth({int(k): p for k, p in zip(trajectory.scans, trajectory.poses,
                                                          strict=True)}, truth)
    online_est, online_gt = paired_with_truth(online, truth)
    if len(est) < 2:
        return None
    check = overlay_check(est, gt)
    return {
        "how": "the robot's reducer (its recorded config and seed) re-run in autonomous "
               "mode on the recorded scans",
        "success": success(est, gt),
        "ate_rmse_m": round(ate_rmse(est, gt), 4),
        "anchored_rmse_m": round(anchored_rmse(est, gt), 4),
        "online_ate_rmse_m": round(ate_rmse(online_est, online_gt), 4)
        if len(online_est) > 1 else None,
        "revisit_worst_trans_m": round(check.worst_trans_m, 4) if check.revisits else None,
        "scans": len(est),
    }


def slam_log_summary(events: list[Envelope], geometry: dict[str, Any]) -> dict[str, Any]:
    """`slam_summary` of a log session (grid `geometry`, no floor plan), the log played
    (`log`) and the autonomous comparison (`autonomous`, None in an autonomous session:
    its own figures are that)."""
    g: GridGeometry = geometry_of({"geometry": geometry})
    summary = slam_summary(events, "log", g)
    chunks = [e.body for e in events if isinstance(e.body, SlamLog)]
    played = [e.body.scan for e in events if isinstance(e.body, SlamScan)
              and e.source == "world"]
    summary["log"] = {
        "source": chunks[0].source if chunks else None,
        "scans": len(played),
        "log_seconds": round(float(max(c.stamps_ns[-1] for c in chunks)
                                   - chunks[0].stamps_ns[0]) / 1e9, 3) if chunks else None,
        "reference_trajectory": bool(chunks and len(chunks[0].truth)),
    }
    world = _hello(events, "world")
    if world is not None and isinstance(world.config, dict) and "reading" in world.config:
        summary["log"]["reading"] = world.config["reading"]  # a bag's topics and frames
    hello = _hello(events)
    jisa = hello is not None and isinstance(hello.config, dict) and \
        hello.config.get("mode") == "jisa"
    summary["autonomous"] = autonomous_rerun(events) if jisa else None
    return summary
