"""The SLAM reducers fed plain event lists: the robot's two SCs, the headset's
tracking loss, the coordinator's map edits and bad input, the world's motion."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents.arhmd.agent import HeadsetAgent
from agents.robot.agent import RobotAgent
from agents.sim.scenarios import ARENA_GEOMETRY
from agents.sim.world_agent import WorldAgent
from bus_schema import Envelope, Event
from bus_schema.events import (
    AgentHello,
    Clock,
    Error,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
)
from bus_schema.interventions import CorrectPose, DrawLine, HeadsetMapper, SetCells
from bus_schema.slam import SlamCmd, SlamFinished, SlamMapDelta, SlamPose, SlamScan, SlamTruth
from coordinator.slam_coordinator import SlamCoordinator

G = ARENA_GEOMETRY


class Feed:
    def __init__(self, reducer: Any, agent_id: str, config: dict[str, Any]) -> None:
        self.r = reducer
        self.state = reducer.init(agent_id, config, 7)
        self.seq: dict[str, int] = {}
        self.t = 0

    def __call__(self, source: str, body: Event, dt_ns: int = 100_000_000) -> list[Event]:
        self.t += dt_ns
        seq = self.seq.get(source, 0)
        self.seq[source] = seq + 1
        self.state, out = self.r.step(self.state, Envelope("s", source, seq, self.t, body))
        return list(out)


def _drive(world: Feed, robot: Feed, ticks: int) -> list[Event]:
    """Close the loop world -> robot -> world for some ticks; the robot's outputs."""
    outs: list[Event] = []
    for _ in range(ticks):
        for ev in world("launcher", Clock()):
            if isinstance(ev, SlamScan):
                for o in robot("world", ev, 0):
                    outs.append(o)
                    if isinstance(o, SlamCmd):
                        world("robot", o, 0)
    return outs


def _pair(**robot_cfg: Any) -> tuple[Feed, Feed]:
    from agents.sim.world_agent import start_pose

    start = list(start_pose("arena"))
    world = Feed(WorldAgent(), "world", {"scenario": "arena", "start": start})
    robot = Feed(RobotAgent(), "robot", {"geometry": G, "start": start, "particles": 8,
                                         **robot_cfg})
    return world, robot


def test_low_n_eff_stops_the_robot_until_the_supervisor_answers() -> None:
    world, robot = _pair(r_th=1.01, goals=[[8.5, 1.0]])  # every full update asks
    outs = _drive(world, robot, 40)
    req = next(o for o in outs if isinstance(o, HelpRequest))
    assert req.task == "pose_estimation" and req.no_response_strategy == "wait"
    assert req.blocking and req.sc_metric == "n_eff_ratio" and req.sc_value < req.sc_threshold
    stop = outs[outs.index(req) - 1]
    assert isinstance(stop, SlamCmd) and (stop.v, stop.w) == (0.0, 0.0)
    # the update that made it doubt is held: its scan is in no map until the answer
    assert robot.state.slam.held
    assert not isinstance(outs[outs.index(req) - 2], SlamMapDelta)
    pose = world.state.truth.copy()
    more = _drive(world, robot, 30)
    assert not any(isinstance(o, HelpRequest) for o in more)  # one question at a time
    assert np.allclose(world.state.truth, pose)  # nothing moves while it waits
    # a correction: particles drawn around the human pose, a corrected estimate out
    truth = world.state.truth
    out = robot("coordinator", HelpResponse(req.request_id, "edit", "supervisor", edit={
        "x": float(truth[0]), "y": float(truth[1]), "theta": float(truth[2])}))
    corrected = [o for o in out if isinstance(o, SlamPose)]
    assert corrected and corrected[0].corrected
    assert not robot.state.slam.held and any(isinstance(o, SlamMapDelta) for o in out)
    # the estimate carries the particles, drawn around the human pose (a copy)
    assert np.array_equal(corrected[0].particles, robot.state.slam.poses)
    assert corrected[0].particles is not robot.state.slam.poses
    assert corrected[0].particles.shape == (8, 3)
    assert np.hypot(*(np.array(corrected[0].pose[:2]) - truth[:2])) < 0.3
    assert any(isinstance(o, SlamCmd) and (o.v, o.w) != (0.0, 0.0)
               for o in out + _drive(world, robot, 3))  # it drives on


def test_with_a_pose_timeout_the_robot_goes_on_alone_when_nobody_answers() -> None:
    """`pose_timeout_s`: the request says so (time-out default approve), and the
    coordinator's time-out (or its closing for an absent supervisor) resumes the robot
    with its own estimate."""
    world, robot = _pair(r_th=1.01, goals=[[8.5, 1.0]], pose_timeout_s=60.0)
    outs = _drive(world, robot, 40)
    req = next(o for o in outs if isinstance(o, HelpRequest))
    assert (req.no_response_strategy, req.timeout_ns, req.default_decision) == \
        ("timeout_default", 60_000_000_000, "approve")
    assert robot.state.slam.held
    out = robot("coordinator", HelpTimeout(req.request_id, "timeout_default", "approve"))
    assert not robot.state.slam.held and robot.state.counts["pose_kept"] == 1
    assert any(isinstance(o, SlamCmd) and (o.v, o.w) != (0.0, 0.0)
               for o in out + _drive(world, robot, 3))


def test_bad_pose_answers_and_interventions_are_rejected() -> None:
    world, robot = _pair(r_th=1.01, goals=[[8.5, 1.0]])
    req = next(o for o in _drive(world, robot, 40) if isinstance(o, HelpRequest))
    out = robot("coordinator", HelpResponse(req.request_id, "edit", "supervisor",
                                            edit={"x": "a", "y": 0, "theta": 0}))
    assert any(isinstance(o, Error) for o in out)
    # an unusable pose keeps the estimate: the held update goes on, not left held
    assert any(isinstance(o, SlamPose) for o in out) and not robot.state.slam.held
    out = robot("coordinator", Intervention("i0", "robot", CorrectPose(float("nan"), 0.0, 0.0)))
    assert isinstance(out[0], Error) and "not finite" in out[0].reason
    out = robot("coordinator", Intervention("i1", "robot", CorrectPose(500.0, 0.0, 0.0)))
    assert isinstance(out[0], Error) and "outside the map" in out[0].reason
    out = robot("coordinator", Intervention("i2", "robot", HeadsetMapper(True)))
    assert isinstance(out[0], Error)
    out = robot("coordinator", Intervention("i3", "robot", CorrectPose(1.0, 1.0, 0.0)))
    assert isinstance(out[0], SlamPose) and out[0].corrected


def test_unreachable_goal_asks_for_the_area_and_moves_on() -> None:
    world, robot = _pair(goals=[[20.0, 4.0], [3.0, 1.0]], r_th=0.0)
    outs = _drive(world, robot, 5)
    req = next(o for o in outs if isinstance(o, HelpRequest))
    assert req.task == "map_area" and req.no_response_strategy == "hold_and_continue"
    assert not req.blocking and req.payload["goal"] == [20.0, 4.0]
    assert robot.state.goal == 1  # on to the next goal without waiting
    x0 = world.state.truth[0]
    outs = _drive(world, robot, 120)
    assert world.state.truth[0] > x0 + 1.0
    assert any(isinstance(o, SlamFinished) for o in outs)


def _mapper(on: bool) -> Intervention:
    return Intervention("iv", "arhmd", HeadsetMapper(on), "supervisor")


def test_headset_maps_only_when_on_and_pauses_on_tracking_loss() -> None:
    h = Feed(HeadsetAgent(), "arhmd", {"geometry": G, "loss_p": 1.0, "publish_every": 1})
    truth = SlamTruth(0, (1.0, 1.0, 0.0), (3.0, 2.5, 0.0))
    assert h("world", truth) == []  # mapper off
    h("coordinator", _mapper(True))
    out = h("world", truth)
    d = out[0]
    assert isinstance(d, SlamMapDelta) and d.layer == "headset" and d.keyframe
    assert (d.values == 100).sum() > 50
    corridor = SlamTruth(1, (1.0, 1.0, 0.0), (18.0, 4.0, 0.0))  # poorly textured walls
    out = h("world", corridor)
    req = next(o for o in out if isinstance(o, HelpRequest))
    assert req.task == "hmd_relocalize"
    assert h("world", corridor) == []  # stopped mapping
    assert isinstance(h("coordinator", HelpResponse("arhmd-9", "approve", "s"))[0], Error)
    h("coordinator", HelpResponse(req.request_id, "edit", "supervisor"))
    out = h("world", corridor)  # the grace period after relocalising: maps again
    assert out and isinstance(out[0], SlamMapDelta)


def _coordinator() -> Feed:
    c = Feed(SlamCoordinator(), "coordinator", {"geometry": G, "supervisors": ["supervisor"]})
    c("arhmd", AgentHello("arhmd", "arhmd", {}, 0, "v"))
    c("robot", AgentHello("robot", "robot", {}, 0, "v"))
    return c


def _key(values: np.ndarray, layer: str = "robot") -> SlamMapDelta:
    return SlamMapDelta(layer, 0, True, G["x0"], G["y0"], G["delta"], G["rows"],  # type: ignore[arg-type]
                        G["cols"], np.zeros(0, np.int64), values.reshape(-1).astype(np.int8))


def test_coordinator_merges_edits_and_maps_and_rejects_bad_edits() -> None:
    c = _coordinator()
    robot = np.full((G["rows"], G["cols"]), -1, np.int8)
    robot[10, 10:20] = 0
    out = c("robot", _key(robot))
    assert isinstance(out[0], SlamMapDelta) and out[0].layer == "global"
    headset = np.full_like(robot, -1)
    headset[10, 12] = 100
    out = c("arhmd", _key(headset, "headset"))
    g = c.state.maps.global_map
    assert g[10, 12] == 100 and g[10, 11] == 0  # occupied wins over free
    out = c("supervisor", Intervention("e1", "coordinator", SetCells(
        np.array([[10, 12], [10, 13]], np.int32), occupied=False), "supervisor"))
    assert c.state.maps.global_map[10, 12] == 0 and out[0].layer == "global"  # type: ignore[attr-defined]
    before = c.state.maps.global_map.copy()
    out = c("supervisor", Intervention("e2", "coordinator", DrawLine(0, 0, 0, 10_000),
                                       "supervisor"))
    assert isinstance(out[0], Error) and "outside" in out[0].reason
    out = c("robot", Intervention("e3", "coordinator", DrawLine(0, 0, 0, 5), "robot"))
    assert isinstance(out[0], Error)
    assert (c.state.maps.global_map == before).all()
    out = c("supervisor", HelpResponse("nobody-1", "approve", "supervisor"))
    assert isinstance(out[0], Error)


def test_world_moves_by_the_command_and_scans_every_other_tick() -> None:
    w = Feed(WorldAgent(), "world", {"scenario": "arena"})
    first = w("launcher", Clock())
    assert [type(e) for e in first] == [SlamScan, SlamTruth]
    w("robot", SlamCmd(0.5, 0.0), 0)
    outs = [e for _ in range(10) for e in w("launcher", Clock())]
    assert sum(isinstance(e, SlamScan) for e in outs) == 5
    assert abs(w.state.truth[0] - 1.5) < 1e-6  # 10 ticks of 0.1 s at 0.5 m/s
    assert abs(w.state.odom[0] - 1.5) < 0.1 and w.state.odom[0] != w.state.truth[0]


def test_teleoperated_world_halts_while_the_robot_waits_for_its_pose() -> None:
    w = Feed(WorldAgent(), "world", {"scenario": "loop", "teleop": True})
    for _ in range(20):
        w("launcher", Clock())
    moved = w.state.truth.copy()
    assert moved[0] > 0.5  # the operator drives along the path
    w("robot", SlamCmd(0.0, 0.0, "awaiting pose"), 0)
    for _ in range(10):
        w("launcher", Clock())
    assert np.allclose(w.state.truth, moved)
    w("robot", SlamCmd(0.0, 0.0, "resume"), 0)
    w("launcher", Clock())
    assert w.state.truth[0] > moved[0]


def test_a_correction_is_not_pulled_back_to_the_overruled_pose() -> None:
    """The last scan is in every particle's map at the estimate the supervisor
    overrules; a correction must not climb back onto that imprint."""
    world, robot = _pair(r_th=0.0, goals=[[8.5, 1.0]])
    _drive(world, robot, 60)
    est = robot.state.pose.copy()
    # a human pose 0.25 m to the side of the estimate, along the corridor
    mu = est + np.array([0.25 * np.cos(est[2]), 0.25 * np.sin(est[2]), 0.0])
    out = robot("coordinator", Intervention("i0", "robot", CorrectPose(*map(float, mu))))
    corrected = next(o for o in out if isinstance(o, SlamPose))
    assert corrected.corrected
    # within the correction's spread (0.05 m) of the human pose, not back at est
    assert np.hypot(*(np.array(corrected.pose[:2]) - mu[:2])) < 0.15


def test_a_wide_particle_cloud_asks_even_when_n_eff_is_high() -> None:
    world, robot = _pair(r_th=0.0, spread_th=1e-4, goals=[[8.5, 1.0]])
    # Four full updates: at the first ones every particle can take the same climb from
    # the odometry's start in the same map (a cloud of no spread); the fourth's cloud is
    # 0.12 mm wide (without the weak-direction search the third's was already 0.26 mm).
    req = next(o for o in _drive(world, robot, 80) if isinstance(o, HelpRequest))
    assert req.task == "pose_estimation" and req.sc_metric == "pose_spread_m"
    assert req.sc_value > req.sc_threshold == 1e-4
    assert req.payload["spread_m"] == req.sc_value
    _, quiet = _pair(r_th=0.0, spread_th=0.0, goals=[[8.5, 1.0]])  # 0: trigger off
    assert not any(isinstance(o, HelpRequest) for o in _drive(_pair()[0], quiet, 40))


def test_teleoperated_robot_publishes_its_trajectory_when_the_path_is_driven() -> None:
    from agents.sim.world_agent import start_pose
    from bus_schema.slam import SlamTrajectory

    start = list(start_pose("loop"))
    world = Feed(WorldAgent(), "world", {"scenario": "loop", "teleop": True, "start": start})
    robot = Feed(RobotAgent(), "robot", {"geometry": G, "start": start, "particles": 4,
                                         "teleop": True, "mode": "autonomous"})
    scans = [ev.scan for _ in range(30) for ev in world("launcher", Clock())
             if isinstance(ev, SlamScan) and not robot("world", ev, 0)[:0]]
    assert robot("supervisor", SlamFinished(detail="not the world")) == []
    out = robot("world", SlamFinished(detail="end of the tele-operated path"))
    traj = next(o for o in out if isinstance(o, SlamTrajectory))
    assert list(traj.scans) == scans
    assert np.array_equal(traj.poses, robot.state.slam.trajectory())
    assert isinstance(out[-1], SlamFinished) and out[-1].detail.startswith("end of")
    assert robot("world", SlamFinished()) == []  # once


def test_summary_judges_the_final_trajectory_and_reports_the_published_poses() -> None:
    """Published poses follow whichever particle was best at each scan; the result
    judged is the trajectory the robot publishes when it finishes."""
    from bus_schema.slam import SlamTrajectory
    from recorder.slam_summary import slam_summary

    n = 120
    x = np.linspace(0.0, 1.0, n)  # out and back: scan k and n-1-k are one place
    truth = np.stack([np.where(np.arange(n) < n // 2, x * 6, (1 - x) * 6), np.zeros(n),
                      np.zeros(n)], axis=1)
    events: list[Envelope] = []
    cov = np.eye(3) * 1e-4
    for k in range(n):
        published = truth[k] + (np.array([0.5, 0.0, 0.0]) if k >= n - 10 else 0.0)
        events.append(Envelope("s", "world", k, k, SlamTruth(k, tuple(truth[k]), (0, 0, 0))))
        events.append(Envelope("s", "robot", k, k, SlamPose(
            k, tuple(published), tuple(published), cov, 4.0, True)))
    events.append(Envelope("s", "robot", n, n, SlamTrajectory(
        np.arange(n, dtype=np.int64), truth + np.array([0.01, 0.01, 0.0]))))
    # a run the robot did not finish is no success, however good its poses so far
    assert not slam_summary(events, world="loop")["success"]
    events.append(Envelope("s", "robot", n + 1, n, SlamFinished(1, 0)))
    s = slam_summary(events, world="loop")
    assert s["judged_on"] == "trajectory" and s["robot_finished"]
    assert s["success"] and s["revisit_worst_trans_m"] < 1e-6
    assert not s["online_success"] and s["online_revisit_worst_trans_m"] > 0.4
    s = slam_summary([e for e in events if not isinstance(e.body, SlamTrajectory)],
                     world="loop")  # no trajectory: the published poses
    assert s["judged_on"] == "published poses" and not s["success"]


def test_an_unasked_correction_is_not_turned_by_the_stale_scan() -> None:
    """With nothing held, the last scan is in every map at the overruled pose: it must
    not move or turn the drawn particles (it once turned corrected headings by
    degrees). The next full update matches the draws, within the correction's
    ellipse."""
    world, robot = _pair(r_th=0.0, goals=[[8.5, 1.0]])
    _drive(world, robot, 60)
    est = robot.state.pose.copy()
    mu = est + np.array([0.1, -0.1, np.radians(2.0)])
    robot.state.correction_sigma = np.diag([1e-4, 1e-4, 1e-4]) ** 2  # the draw is mu
    out = robot("coordinator", Intervention("i0", "robot", CorrectPose(*map(float, mu))))
    corrected = next(o for o in out if isinstance(o, SlamPose))
    assert np.allclose(corrected.pose, mu, atol=1e-3)
    assert robot.state.slam.memory.prior is not None
    updated = [o for o in _drive(world, robot, 12) if isinstance(o, SlamPose) and o.updated]
    assert updated and robot.state.slam.memory.prior is None  # consumed by the update


def _held_filter(particles: int = 10, **options: Any) -> tuple[Any, Any, Any]:
    """An RBPF on the arena fed until its first held full update (ask_below > 1);
    ``options``: further ``SlamConfig`` fields."""
    from dataclasses import replace

    from agents.robot.config import SlamConfig
    from agents.robot.rbpf import RBPF
    from agents.sim.scenarios import arena, simulate

    run = simulate(arena(), "C", seed=0, max_scans=200)
    slam = RBPF(SlamConfig(particles=particles, **options), seed=3,
                initial_pose=tuple(run.ground_truth[0]))
    for k, scan in enumerate(run.scans):
        out = slam.step(replace(scan, ask_below=1.01) if k > 40 else scan)
        if slam.held:
            return slam, out, run.ground_truth[k]
    raise AssertionError("no full update was held")


def test_a_held_update_keeps_its_scan_out_of_the_map_until_approved() -> None:
    from agents.robot.events import MapDelta, PoseApproval, PoseEstimate

    slam, out, _ = _held_filter()
    assert len(out) == 1 and isinstance(out[0], PoseEstimate) and out[0].held
    assert out[0].updated and not out[0].resampled
    before = slam.maps.logodds(slam.best).copy()
    nodes = slam.trajectory().copy()
    out = slam.step(PoseApproval(1))
    assert not slam.held
    assert isinstance(out[0], PoseEstimate) and not out[0].corrected
    assert isinstance(out[1], MapDelta)
    assert not np.array_equal(slam.maps.logodds(slam.best), before)  # now it is drawn
    assert np.array_equal(slam.trajectory(), nodes)  # the nodes stand as they were
    assert slam.step(PoseApproval(2)) == []  # nothing held any more


def test_a_held_correction_moves_the_held_nodes_and_draws_the_scan_there() -> None:
    from agents.robot.events import MapDelta, PoseCorrection, PoseEstimate
    from agents.robot.rbpf import GATE_CHI2, mahalanobis2

    slam, _, truth = _held_filter(correction_gate=True)
    mu = np.asarray(truth, dtype=np.float64) + np.array([0.3, 0.0, 0.0])
    sigma = np.diag([0.05, 0.05, np.radians(2.0)]) ** 2
    out = slam.step(PoseCorrection(1, mu, sigma))
    assert not slam.held
    est = out[0]
    assert isinstance(est, PoseEstimate) and est.corrected and isinstance(out[1], MapDelta)
    # the held scan's node is the corrected particle's pose, inside the ellipse (gated)
    node = slam.trajectory()[-1]
    assert mahalanobis2(node[None, :], mu, sigma)[0] <= 2 * GATE_CHI2
    assert np.hypot(*(node[:2] - mu[:2])) < 0.3


def test_a_held_correction_lets_the_map_decide_the_pose_near_it() -> None:
    """By default the supervisor's pose starts the climbs, which may leave its ellipse
    for where the map fits; ``correction_gate`` keeps them inside it."""
    from agents.robot.events import PoseCorrection
    from agents.robot.rbpf import GATE_CHI2, mahalanobis2

    offset = np.array([0.06, -0.04, 0.01])
    tiny = np.diag([1e-3, 1e-3, 1e-3]) ** 2
    ends = {}
    for gate in (True, False):
        # the default (no option given) is the gate off
        slam, _, truth = (_held_filter(particles=1, correction_gate=True) if gate
                          else _held_filter(particles=1))
        mu = np.asarray(truth, dtype=np.float64) + offset
        slam.step(PoseCorrection(1, mu, tiny))
        ends[gate] = (slam.update_poses[0].copy(), mu, np.asarray(truth))
    # with the gate the scan matching may not carry the particle out of the tiny
    # ellipse (one particle: no weighting can choose one that stayed)
    gated, mu, truth = ends[True]
    assert np.abs(gated - mu).max() < 0.01
    free, mu, truth = ends[False]
    assert mahalanobis2(free[None, :], mu, tiny)[0] > GATE_CHI2  # it left the ellipse
    # for the map's pose: nearer the truth (the map is built from it) than the answer
    assert np.hypot(*(free[:2] - truth[:2])) < 0.5 * np.hypot(*offset[:2])


def test_a_held_correction_weights_by_the_likelihood_and_the_prior_ratio(
        monkeypatch: Any) -> None:
    """The particles of a held correction are weighted by the scan likelihood times the
    prior's ratio at the matched and the drawn pose; without ``correction_prior_ratio``
    by the likelihood alone."""
    from agents.robot import rbpf as rbpf_module
    from agents.robot.events import PoseCorrection

    real_likelihood = rbpf_module.likelihood
    real_weigh = rbpf_module.RBPF._weigh_and_resample
    for ratio in (True, False):
        slam, _, truth = _held_filter(particles=6, correction_prior_ratio=ratio)
        seen: dict[str, Any] = {}

        def spy_likelihood(*args: Any, _seen: dict[str, Any] = seen, **kw: Any) -> Any:
            out = real_likelihood(*args, **kw)
            _seen["ll"] = out[1].copy()
            return out

        def spy_weigh(self: Any, _seen: dict[str, Any] = seen) -> bool:
            _seen["weights"] = self.log_weights.copy()
            return bool(real_weigh(self))

        monkeypatch.setattr(rbpf_module, "likelihood", spy_likelihood)
        monkeypatch.setattr(rbpf_module.RBPF, "_weigh_and_resample", spy_weigh)
        mu = np.asarray(truth, dtype=np.float64) + np.array([0.06, -0.04, 0.01])
        slam.step(PoseCorrection(1, mu, np.diag([0.05, 0.05, np.radians(2.0)]) ** 2))
        assert np.array_equal(seen["weights"], seen["ll"]) is not ratio


def test_mahalanobis_wraps_the_heading() -> None:
    from agents.robot.rbpf import mahalanobis2

    sigma = np.diag([0.1, 0.1, 0.1]) ** 2
    d2 = mahalanobis2(np.array([[0.1, 0.0, np.pi - 0.05], [0.0, 0.0, 0.0]]),
                      np.array([0.0, 0.0, -np.pi + 0.05]), sigma)
    assert np.allclose(d2, [2.0, (np.pi - 0.05) ** 2 / 0.01])


def test_the_robot_config_chooses_the_filter_and_refuses_unknown_fields() -> None:
    base = {"geometry": G, "start": [1.0, 1.0, 0.0], "particles": 4}
    default = RobotAgent().init("robot", base, 1).slam.config
    single = RobotAgent().init("robot", {**base, "filter": {"unbiased_refine": False}},
                               1).slam.config
    assert default.unbiased_refine and not single.unbiased_refine
    assert single.replace(unbiased_refine=True) == default  # nothing else changed
    with pytest.raises(ValueError, match=r"unknown or not settable.*'particles'"):
        RobotAgent().init("robot", {**base, "filter": {"particles": 9}}, 1)
    with pytest.raises(ValueError, match=r"unknown or not settable.*'refine'"):
        RobotAgent().init("robot", {**base, "filter": {"refine": 1}}, 1)


def test_the_first_update_after_an_unasked_correction_is_matched_but_not_refined(
        monkeypatch: Any) -> None:
    """The climbs within the correction's ellipse (whatever ``correction_gate`` says for
    held corrections), no line refinement (whose precision pulls the pose back onto the
    scans the maps hold at the overruled pose) and no fusion; every other full update is
    refined, and ``refine_after_correction`` restores the refinement there too."""
    from agents.robot import rbpf as rbpf_module
    from agents.robot.config import SlamConfig
    from agents.robot.events import PoseCorrection
    from agents.robot.rbpf import RBPF
    from agents.sim.scenarios import arena, simulate

    run = simulate(arena(), "C", seed=0, max_scans=160)
    real = rbpf_module.refine_lines_spread
    for refine_after in (False, True):
        slam = RBPF(SlamConfig(particles=5, refine_after_correction=refine_after), seed=1,
                    initial_pose=tuple(run.ground_truth[0]))
        refined_at: list[int] = []  # the filter's full-update count at each refinement

        def spy(*args: Any, _slam: Any = slam, _at: list[int] = refined_at,
                **kwargs: Any) -> Any:
            _at.append(_slam.updates)
            return real(*args, **kwargs)

        monkeypatch.setattr(rbpf_module, "refine_lines_spread", spy)
        for scan in run.scans[:80]:
            slam.step(scan)
        assert refined_at and slam.memory.prior is None
        mu = slam.trajectory()[-1] + np.array([0.05, -0.05, 0.01])
        slam.step(PoseCorrection(run.scans[79].stamp_ns, mu, np.diag([1e-3, 1e-3, 1e-4])))
        corrected_at = slam.updates
        for scan in run.scans[80:]:
            slam.step(scan)
            if slam.updates > corrected_at + 1:
                break
        assert slam.memory.prior is None and slam.updates > corrected_at + 1
        # The update right after the correction: refined only with the option.
        assert ((corrected_at + 1) in refined_at) is refine_after
        assert (corrected_at + 2) in refined_at  # the next one as always


def test_an_unasked_correction_keeps_the_next_match_in_its_ellipse_unless_told_not_to(
        ) -> None:
    """By default the first full update after an unasked correction keeps each match
    inside the correction's ellipse (moved by the odometry since); ``unasked_gate=False``
    lets the map decide."""
    from agents.robot.config import SlamConfig
    from agents.robot.events import PoseCorrection
    from agents.robot.motion_model import compose, relative_motion
    from agents.robot.rbpf import GATE_CHI2, RBPF, mahalanobis2
    from agents.sim.scenarios import arena, simulate

    run = simulate(arena(), "C", seed=0, max_scans=160)
    offset = np.array([0.06, -0.04, 0.01])
    tiny = np.diag([1e-3, 1e-3, 1e-3]) ** 2
    # No motion noise: a match the gate refuses leaves the pose exactly where the
    # correction, moved by the odometry, puts it.
    still = {"srr": 0.0, "srt": 0.0, "str": 0.0, "stt": 0.0, "particles": 1}
    distance = {}
    for gate in (True, False):
        # the default (no option given) is the gate on
        cfg = SlamConfig(**still) if gate else SlamConfig(**still, unasked_gate=False)
        slam = RBPF(cfg, seed=1, initial_pose=tuple(run.ground_truth[0]))
        for scan in run.scans[:80]:
            slam.step(scan)
        mu = slam.trajectory()[-1] + offset
        slam.step(PoseCorrection(run.scans[79].stamp_ns, mu, tiny))
        assert slam.memory.prior is not None
        odom_then = slam.memory.prior[2]
        corrected_at = slam.updates
        for scan in run.scans[80:]:
            slam.step(scan)
            if slam.updates > corrected_at:
                break
        assert slam.updates == corrected_at + 1 and slam.memory.last_odom is not None
        mu_now = compose(mu, relative_motion(odom_then, slam.memory.last_odom))
        distance[gate] = mahalanobis2(slam.update_poses[:1], mu_now, tiny)[0]
    assert distance[True] <= GATE_CHI2  # the match stayed inside, or was refused
    assert distance[False] > GATE_CHI2  # the map's pose, outside the tiny ellipse


def test_degeneracy_is_low_where_a_match_pins_only_one_direction() -> None:
    from agents.robot.scan_matcher import degeneracy

    corridor = np.array([[[1.0, 0.0, 0.0], [0.0, 100.0, 0.0], [0.0, 0.0, 5.0]]] * 3)
    room = np.array([[[50.0, 0.0, 0.0], [0.0, 50.0, 0.0], [0.0, 0.0, 5.0]]])
    assert degeneracy(corridor) == pytest.approx(0.01)
    assert degeneracy(room) == pytest.approx(1.0)
    assert degeneracy(np.zeros((2, 3, 3))) == 0.0


def test_a_robot_in_a_long_corridor_asks_before_its_drift_grows() -> None:
    """The second SC: metres travelled on degenerate matches; with it off, the same drive
    asks nothing (N_eff never falls below 0)."""
    from agents.sim.world_agent import start_pose

    def drive(**extra: Any) -> list[Event]:
        start = list(start_pose("loop"))
        world = Feed(WorldAgent(), "world", {"scenario": "loop", "start": start,
                                             "teleop": True})
        robot = Feed(RobotAgent(), "robot", {"geometry": {"x0": -3.0, "y0": -3.0,
                                                          "delta": 0.05, "rows": 821,
                                                          "cols": 1121},
                                             "start": start, "particles": 8,
                                             "teleop": True, "r_th": 0.0, **extra})
        return _drive(world, robot, 300)

    asked = [o for o in drive(degenerate_travel_m=2.0) if isinstance(o, HelpRequest)]
    assert asked and asked[0].sc_metric == "degenerate_travel_m"
    assert asked[0].sc_value > asked[0].sc_threshold == 2.0
    assert not [o for o in drive() if isinstance(o, HelpRequest)]


def test_a_robot_that_learns_asks_less_of_a_supervisor_who_approves_every_pose() -> None:
    """Learning from answers: the N_eff threshold is scaled by what the answers bought
    (`threshold_scale`), each answer to a pose request is counted (an edit changed the
    pose, an approval or a decline did not, a time-out teaches nothing), and what is
    learned is part of the robot's state."""
    from agents.interaction.profile import AnswerProfile, threshold_scale

    approver = AnswerProfile("alice")
    for _ in range(30):
        approver.update("pose_estimation", False)
    # r_th 20: scaled down it is still above 1, so the first update it may asks
    world, robot = _pair(r_th=20.0, goals=[[8.5, 1.0]], learn_from_answers=True,
                         profile=approver.to_json(), cooldown_updates=0)
    _, plain = _pair(r_th=20.0, goals=[[8.5, 1.0]], cooldown_updates=0)
    assert robot.r.digest(robot.state) != plain.r.digest(plain.state)
    scale = threshold_scale(approver, "pose_estimation")
    assert 0.05 < scale < 0.2
    outs = _drive(world, robot, 60)
    asked = [o for o in outs if isinstance(o, HelpRequest)]
    assert asked and asked[0].sc_threshold == round(20.0 * scale, 6)
    learned = robot.state.learned
    assert learned is not None
    before = learned.tasks["pose_estimation"].asked
    # answers are counted: approve and decline keep the pose, an edit changes it
    for decision, changed in (("approve", 0.0), ("decline", 0.0), ("edit", 1.0)):
        robot.state.pending, robot.state.phase = "robot-99", "awaiting_pose"
        robot.state.slam.memory.held = None
        edit = {"x": 1.0, "y": 1.0, "theta": 0.0} if decision == "edit" else None
        s0 = learned.tasks["pose_estimation"].changed
        robot("coordinator", HelpResponse("robot-99", decision, "supervisor", edit=edit))
        assert learned.tasks["pose_estimation"].changed == \
            pytest.approx(s0 * learned.forget + changed)
    assert learned.tasks["pose_estimation"].asked == pytest.approx(
        ((before * learned.forget + 1) * learned.forget + 1) * learned.forget + 1)
    robot.state.pending, robot.state.phase = "robot-100", "awaiting_pose"
    counts = learned.digest_part()
    robot("coordinator", HelpTimeout("robot-100", "timeout_default", "approve"))
    assert learned.digest_part() == counts  # a time-out teaches nothing


def test_learning_scales_the_spread_and_degeneracy_triggers_the_other_way() -> None:
    from agents.interaction.profile import AnswerProfile

    p = AnswerProfile("bob")
    for k in range(20):
        p.update("pose_estimation", k % 5 == 0)  # one pose in five changed
    rate = p.change_rate("pose_estimation")
    _, robot = _pair(r_th=0.5, spread_th=0.2, degenerate_travel_m=10.0,
                     learn_from_answers=True, profile=p.to_json())
    r_th, spread_th, travel = robot.r._thresholds(robot.state)
    scale = rate / 0.5
    assert (r_th, spread_th, travel) == pytest.approx((0.5 * scale, 0.2 / scale, 10 / scale))
    never = AnswerProfile("carol", forget=1.0)
    never.tasks["pose_estimation"] = type(p.tasks["pose_estimation"])(1e9, 0.0, 0.0)
    _, robot = _pair(r_th=0.5, spread_th=0.2, learn_from_answers=True,
                     profile=never.to_json())
    r_th, spread_th, _ = robot.r._thresholds(robot.state)
    assert r_th < 1e-8 and spread_th > 1e6  # all but never asked
    _, robot = _pair(r_th=0.5, spread_th=0.2)  # no learning: as configured
    assert robot.r._thresholds(robot.state) == (0.5, 0.2, 0.0)
