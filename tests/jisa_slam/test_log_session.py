"""JISA sessions on a recorded laser log (`--scenario slam-log --log PATH`): the log
world plays what the launcher read, the robot keeps the scans that arrive while it
waits for a pose and filters them after the answer, the summary compares with the
same robot run alone. A small corrected CARMEN log written here from the simulator
exercises the whole path without the shared data; the shared Freiburg log, when
present, is the real thing."""

from __future__ import annotations

import dataclasses
import gzip
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rich.console import Console
from typer.testing import CliRunner

from agents.sim.carmen import read_carmen
from agents.sim.log_world import LogWorldAgent, log_chunks
from agents.sim.scenarios import scenario, simulate
from bus_schema import Envelope
from bus_schema.events import HelpRequest, HelpResponse, TimerFired, TimerSet
from bus_schema.slam import SlamFinished, SlamPose, SlamScan, SlamTrajectory, SlamTruth
from coordinator.cli.app import app
from coordinator.session.inprocess import run_in_process
from coordinator.session.launcher import Launcher
from coordinator.session.slam_log_scenarios import LogError, read_log, slam_log_scenario
from recorder.reader import read_envelopes
from recorder.replay import verify
from tests.slam.conftest import shared_freiburg

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()
#: A robot that asks at every full update it may (after a cool-down of 2), and a
#: supervisor slow enough (4-8 s, two to four scans of the log) that scans pile up.
ASKING = {"r_th": 1.01, "cooldown_updates": 2}
SLOW = {"latency_min_s": 4.0, "latency_mean_s": 6.0, "no_response_p": 0.0}


def sim_log(path: Path, raw_scans: int = 300, corrected: bool = True) -> Path:
    """A corrected CARMEN log of the simulated loop (one scan a metre, as the shared
    logs are thinned), gzipped like them."""
    run = simulate(scenario("loop"), "C", 0, max_scans=raw_scans).subsampled(1.0)
    with gzip.open(path, "wt") as f:
        f.write("# written by the test from the simulator\n")
        f.write("\n".join(run.carmen_lines(corrected)) + "\n")
    return path


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sim_log(tmp_path_factory.mktemp("log") / "loop-corrected.log.gz")


def _world(events: list[Envelope], kind: type) -> list[Envelope]:
    return [e for e in events if e.source == "world" and isinstance(e.body, kind)]


# ------------------------------------------------------------------ the log world


def test_the_log_world_plays_every_scan_at_its_log_time(small_log: Path) -> None:
    log = read_carmen(small_log)
    chunks = log_chunks(log, small_log.name, 12)
    agent = LogWorldAgent()
    state = agent.init("world", {}, 0)
    seq = 0

    def feed(source: str, stamp: int, body: object) -> list[object]:
        nonlocal state, seq
        seq += 1
        state, out = agent.step(state, Envelope("s", source, seq, stamp, body))  # type: ignore[arg-type]
        return list(out)

    out: list[object] = []
    for c in chunks:
        out = feed("launcher", 0, c)
    scans: list[SlamScan] = []
    while True:
        timers = [o for o in out if isinstance(o, TimerSet)]
        scans += [o for o in out if isinstance(o, SlamScan)]
        if not timers:
            break
        out = feed("world", timers[0].due_ns, TimerFired(timers[0].timer_id, timers[0].due_ns))
    assert isinstance(out[-1], SlamFinished)
    assert [s.scan for s in scans] == list(range(12))
    for s, orig in zip(scans, log.scans, strict=False):
        assert s.odom == pytest.approx(tuple(orig.odom))
        # a no-return reading is `max_range`, past every reading the filter uses
        finite = np.isfinite(orig.ranges)
        assert np.array_equal(s.ranges[finite], orig.ranges[finite])
        assert np.all(s.ranges[~finite] == s.max_range) and s.max_range > 80.0
    # a chunk out of order is refused and changes nothing
    fresh = agent.init("world", {}, 0)
    _, rejected = agent.step(fresh, Envelope("s", "launcher", 0, 0,
                                             dataclasses.replace(chunks[0], first=5)))
    assert [type(r).__name__ for r in rejected] == ["Error"] and fresh.received == 0
    assert "expected the chunk at scan 0" in rejected[0].reason  # type: ignore[attr-defined]


def test_a_log_too_long_for_one_message_comes_in_chunks(small_log: Path) -> None:
    log = read_carmen(small_log)
    long = type(log)(log.scans * 40, [], np.vstack([log.ground_truth] * 40), True, log.beams)
    chunks = log_chunks(long, "long", None)
    assert len(chunks) > 1 and sum(len(c.stamps_ns) for c in chunks) == len(long.scans)
    assert [c.first for c in chunks] == [sum(len(c.stamps_ns) for c in chunks[:k])
                                        for k in range(len(chunks))]


# ------------------------------------------------------------------ sessions in-process


def test_a_pose_request_keeps_the_scans_and_filters_them_after_the_answer(
        small_log: Path) -> None:
    sc = slam_log_scenario("jisa", small_log, particles=10, robot=ASKING, supervisor=SLOW)
    res = run_in_process(sc, 3)
    assert res.reason == "done"
    ev = res.events
    played = [e.body.scan for e in _world(ev, SlamScan)]
    assert played == list(range(len(read_carmen(small_log).scans)))
    traj = [e.body for e in ev if isinstance(e.body, SlamTrajectory)]
    assert len(traj) == 1 and traj[0].scans.tolist() == played  # every scan, once, in order
    stamp_of = {e.body.scan: e.stamp_ns for e in _world(ev, SlamScan)}
    asked = {e.body.request_id: e.stamp_ns for e in ev if isinstance(e.body, HelpRequest)
             and e.source == "robot"}
    answered = {e.body.request_id: e.stamp_ns for e in ev
                if isinstance(e.body, HelpResponse) and e.source == "coordinator"}
    assert len(asked) >= 3 and set(asked) == set(answered)
    late = 0
    for rid, t0 in asked.items():
        t1 = answered[rid]
        # the log played on while the robot waited...
        during = [k for k, t in stamp_of.items() if t0 < t < t1]
        assert during, rid
        # ...and the robot published nothing for those scans before the answer
        poses = [e for e in ev if isinstance(e.body, SlamPose) and e.source == "robot"
                 and e.body.scan in during]
        assert poses and all(p.stamp_ns >= t1 for p in poses)
        late += len(during)
    s = sc.summarize["slam"](res.events)
    assert s["scans"] == len(played) and s["scans_waiting_for_pose"] == 0
    assert s["requests"]["pose_estimation"] == len(asked) and late >= len(asked)
    assert s["ate_rmse_m"] is not None and s["robot_map_f1"] is None  # no floor plan
    assert s["autonomous"]["scans"] == len(played)


def test_the_summarys_autonomous_run_is_the_autonomous_session(small_log: Path) -> None:
    jisa = slam_log_scenario("jisa", small_log, 20, particles=10, robot=ASKING)
    alone = slam_log_scenario("autonomous", small_log, 20, particles=10, robot=ASKING)
    s = jisa.summarize["slam"](run_in_process(jisa, 4).events)
    a = alone.summarize["slam"](run_in_process(alone, 4).events)
    assert a["autonomous"] is None and s["requests"]
    assert s["autonomous"]["ate_rmse_m"] == a["ate_rmse_m"]
    assert s["autonomous"]["online_ate_rmse_m"] == a["online_ate_rmse_m"]
    assert s["autonomous"]["anchored_rmse_m"] == a["anchored_rmse_m"] >= a["ate_rmse_m"]


# ------------------------------------------------------------------ refusals


def test_a_log_without_a_reference_is_refused_for_the_simulated_supervisor(
        tmp_path: Path) -> None:
    raw = sim_log(tmp_path / "raw.log.gz", 60, corrected=False)
    with pytest.raises(LogError, match="no reference trajectory"):
        slam_log_scenario("jisa", raw)
    assert slam_log_scenario("autonomous", raw).name == "slam-log-autonomous"
    assert slam_log_scenario("jisa", raw, simulated_supervisor=False).name == "slam-log"


def _refused_in_one_line(tmp_path: Path, args: list[str], message: str) -> None:
    """`jisa launch ARGS` exits 2 with `message` in its one stderr line, and makes no
    output directory."""
    res = runner.invoke(app, ["launch", *args, "--out", str(tmp_path / "run")])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], res.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(("args", "message"), [
    (["--scenario", "slam-log", "--log", "{dir}/nope.log"], "no such log file"),
    (["--scenario", "slam-log", "--log", "{dir}"], "is a directory"),
    (["--scenario", "slam-log", "--log", "{notes}"], "the log has no laser scans"),
    (["--scenario", "slam-log", "--log", "{bad}"], "line 1: FLASER with 3 beams"),
    (["--scenario", "slam-log", "--log", "{gz}"], "not a CARMEN log it can play"),
    (["--scenario", "slam-log", "--log", "{raw}"], "no reference trajectory"),
    (["--scenario", "slam-log"], "give --log PATH"),
    (["--scenario", "slam", "--log", "{raw}"], "--log and --log-scans are for slam-log"),
    (["--scenario", "slam-log", "--log", "{raw}", "--log-scans", "1"], "--log-scans"),
])
def test_a_bad_log_is_one_line_and_exit_2(tmp_path: Path, args: list[str],
                                          message: str) -> None:
    files = {"notes": tmp_path / "notes.txt", "bad": tmp_path / "bad.log",
             "gz": tmp_path / "broken.log.gz"}
    files["notes"].write_text("these are my notes\n")
    files["bad"].write_text("FLASER 3 1.0 2.0\n")
    files["gz"].write_bytes(b"\x1f\x8b\x08 not really gzip")
    files["raw"] = sim_log(tmp_path / "raw.log.gz", 40, corrected=False)
    _refused_in_one_line(tmp_path, [a.format(dir=tmp_path, **files) for a in args], message)


def test_the_log_scenarios_are_listed_and_explained() -> None:
    res = runner.invoke(app, ["launch", "--list"])
    assert res.exit_code == 0 and "slam-log " in res.output and "--log PATH" in res.output
    text = runner.invoke(app, ["launch", "--help"], env={"COLUMNS": "200"}).output
    assert "--log" in text and "--log-scans" in text


# ------------------------------------------------------------------ real processes


@pytest.mark.integration
def test_a_session_on_a_log_written_here_records_and_replays(small_log: Path,
                                                            tmp_path: Path) -> None:
    sc = slam_log_scenario("jisa", small_log, 16, particles=10, robot=ASKING, supervisor=SLOW)
    result = Launcher(sc, 1, tmp_path / "s", "slamlogtest", console=Console(quiet=True)).run()
    assert result.ok and result.summary["reason"] == "done", result.reason
    events = read_envelopes(tmp_path / "s" / "session.mcap")
    assert [e.body.scan for e in _world(events, SlamTruth)] == list(range(16))
    assert result.summary["slam"]["requests"]["pose_estimation"] >= 2
    assert result.summary["slam"]["autonomous"]["ate_rmse_m"] is not None
    assert verify(tmp_path / "s" / "session.mcap").ok


def test_the_verdict_of_a_log_session_is_the_ate_with_and_without_jisa(small_log: Path,
                                                                      tmp_path: Path) -> None:
    """`jisa launch`'s last line on a log: no map F1 (a log has no floor plan) but the
    ATE with JISA against the robot alone, and the requests; an autonomous session's
    ATE alone; on a log without a reference, no ATE. On a simulated world: success and
    the global map's F1."""
    from coordinator.cli.session import _slam_verdict

    def summary(mode: str, log: Path, **kw: Any) -> dict[str, Any]:
        sc = slam_log_scenario(mode, log, 16, particles=10, **kw)
        return dict(sc.summarize["slam"](run_in_process(sc, 0).events))

    slam = summary("jisa", small_log, robot=ASKING, supervisor=SLOW)
    line, asked = _slam_verdict(slam), sum(slam["requests"].values())
    assert asked >= 2 and "F1" not in line
    assert line == (f"SLAM {'success' if slam['success'] else 'not a success'} on "
                    f"{small_log.name}: ATE {slam['ate_rmse_m']} m with JISA, "
                    f"{slam['autonomous']['ate_rmse_m']} m alone (in the world's frame "
                    f"{slam['anchored_rmse_m']} / {slam['autonomous']['anchored_rmse_m']} m), "
                    f"{asked} requests")
    alone = summary("autonomous", small_log)
    assert alone["autonomous"] is None and alone["ate_rmse_m"] is not None
    assert _slam_verdict(alone).endswith(
        f"on {small_log.name}: ATE {alone['ate_rmse_m']} m ({alone['anchored_rmse_m']} m in "
        "the world's frame), the robot alone")
    raw = sim_log(tmp_path / "raw.log.gz", 60, corrected=False)
    bare = summary("autonomous", raw)
    assert bare["ate_rmse_m"] is None
    assert _slam_verdict(bare) == "SLAM on raw.log.gz (no reference trajectory: no ATE), 0 requests"
    world = {"success": True, "global_map_f1": 0.99, "ate_rmse_m": 0.01}
    assert _slam_verdict(world) == "SLAM success, global map F1 0.99, ATE 0.01 m"
    world["anchored_rmse_m"] = 0.02
    assert _slam_verdict(world) == ("SLAM success, global map F1 0.99, ATE 0.01 m (0.02 m in "
                                    "the world's frame)")
    world["global_map_f1_mapped"] = 0.995
    assert _slam_verdict(world) == ("SLAM success, global map F1 0.99 (0.995 over the area it "
                                    "covers), ATE 0.01 m (0.02 m in the world's frame)")


#: The Freiburg prefix and seed of the test: seed 2's 60 scans hold a pose request the
#: supervisor changes, which lowers the ATE there (0.0376 against 0.0398 m). On the
#: whole log they lower it on seeds 0-2 (mean 0.0430 against 0.0457 m,
#: docs/results/slam-weak-search-default.md) but not on average over seeds 0-8
#: (docs/results/slam-jisa-real-log-held-out.md): this checks the path, not a gain.
PREFIX, SEED = 60, 2


@pytest.mark.integration
def test_jisa_on_the_shared_log_beats_the_robot_alone_and_replays(tmp_path: Path) -> None:
    log = shared_freiburg()
    out = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "coordinator.cli.app", "launch", "--scenario", "slam-log",
         "--log", str(log), "--log-scans", str(PREFIX), "--seed", str(SEED), "--out",
         str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    top = json.loads((out / "summary.json").read_text())
    s = top["slam"]
    assert top["ok"] and top["reason"] == "done" and s["log"]["scans"] == PREFIX
    assert s["decisions"].get("pose_estimation:edit", 0) >= 1
    assert s["ate_rmse_m"] < s["autonomous"]["ate_rmse_m"], (
        "the changed answer no longer lowers the ATE of this prefix: re-measure "
        "docs/results/slam-weak-search-default.md", s["ate_rmse_m"], s["autonomous"])
    check = subprocess.run(
        [sys.executable, "-m", "coordinator.cli.app", "replay", str(out / "session.mcap"),
         "--verify"], cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert check.returncode == 0, check.stdout[-2000:] + check.stderr[-2000:]


# ------------------------------------------------------------------ the aligned judgement


def _judged(judge: str, jump: float) -> HelpResponse:
    """The supervisor's answer at scan 19 of a straight 10 m drive whose estimates drift
    3 degrees about the start (the whole frame turned), the last one `jump` m further
    off across the drive (where the robot stands in its own map)."""
    from agents.supervisor.slam_sim import SlamSupervisor

    sup = SlamSupervisor()
    state = sup.init("supervisor", {
        "geometry": {"x0": -5.0, "y0": -5.0, "delta": 0.05, "rows": 200, "cols": 400},
        "floor_plan": False, "sa": False, "pose_check_s": 0.0, "judge": judge,
        "correction_error_m": 0.0, "correction_error_deg": 0.0}, 0)
    turn = np.radians(3.0)
    rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    for k in range(20):
        truth = np.array([0.5 * k, 0.0, 0.0])
        est = np.array([*(rot @ truth[:2]), turn])
        if k == 19:
            est[1] += jump
        state, _ = sup.step(state, Envelope("s", "world", k, k, SlamTruth(k, tuple(truth),
                                                                           tuple(truth))))
        state, _ = sup.step(state, Envelope("s", "robot", k, k, SlamPose(
            k, tuple(est), tuple(est), np.eye(3) * 1e-4, 10.0, True)))
    req = HelpRequest("robot-1", "robot", "pose_estimation", "n_eff_ratio", 0.1, 0.5,
                      "wait", 0, True, payload={"pose": [float(v) for v in est], "scan": 19})
    return sup._judge_pose(state, req)


def test_the_aligned_judgement_changes_a_pose_off_in_the_map_not_the_map_frames_drift(
        ) -> None:
    # judged in the log's frame, 3 degrees of drift over 9.5 m is an error to correct...
    assert _judged("truth", 0.0).decision == "edit"
    # ...judged in the robot's frame it is none: only a pose off in its own map is
    assert _judged("aligned", 0.0).decision == "approve"
    edit = _judged("aligned", 0.3)
    assert edit.decision == "edit" and isinstance(edit.edit, dict)
    # the answer is where the robot stands in its own (turned) frame, within what the
    # pose off, one of the twenty fitted, moves the best fit (at the end of the lever)
    turn = np.radians(3.0)
    assert edit.edit["x"] == pytest.approx(9.5 * np.cos(turn), abs=0.05)
    assert edit.edit["y"] == pytest.approx(9.5 * np.sin(turn), abs=0.08)
    assert 9.5 * np.sin(turn) + 0.3 - edit.edit["y"] > 0.2  # most of the way back


def test_a_judge_the_supervisor_does_not_know_is_refused_in_one_line() -> None:
    from agents.supervisor.slam_sim import SlamSupervisor, check_behaviour

    assert _judged("map", 0.0).decision in ("approve", "edit")
    with pytest.raises(ValueError, match="judge must be one of truth, map, aligned, not 'oracle'"):
        check_behaviour({"judge": "oracle"})
    with pytest.raises(ValueError, match="judge must be one of"):
        SlamSupervisor().init("supervisor", {
            "geometry": {"x0": 0.0, "y0": 0.0, "delta": 0.05, "rows": 20, "cols": 20},
            "floor_plan": False, "judge": "Aligned"}, 0)
    assert check_behaviour({"judge": "aligned", "late_s": 5}) == {"judge": "aligned", "late_s": 5}
    for config, said in (({"late_s": -1}, "late_s must be a number >= 0, not -1"),
                         ({"approve_tol_m": "0.1"}, "approve_tol_m must be a number"),
                         ({"sa_max_cells": 2.5}, "sa_max_cells must be a whole number"),
                         ({"sa": 1}, "sa must be true or false"),
                         ({"pose_check_s": True}, "pose_check_s must be a number"),
                         ({"no_response_p": 1.5}, "no_response_p is a probability")):
        with pytest.raises(ValueError, match=said):
            check_behaviour(config)
    assert check_behaviour({"pose_check_s": 0, "no_response_p": 1.0, "sa": False}) == \
        {"pose_check_s": 0, "no_response_p": 1.0, "sa": False}


def test_on_a_log_the_supervisor_checks_only_the_robots_newest_pose() -> None:
    """The robot publishes the poses of the scans it kept while waiting late: a pose
    correction, which names no scan, would land on a later scan than the one judged."""
    from agents.supervisor.slam_sim import SlamSupervisor
    from bus_schema.events import Intervention

    sup = SlamSupervisor()
    state = sup.init("supervisor", {
        "geometry": {"x0": -5.0, "y0": -5.0, "delta": 0.05, "rows": 200, "cols": 400},
        "floor_plan": False, "sa": False, "pose_check_s": 1.0, "check_newest_scan": True},
        0)
    for k in range(6):
        state, _ = sup.step(state, Envelope("s", "world", k, k * 10**9, SlamTruth(
            k, (0.5 * k, 0.0, 0.0), (0.5 * k, 0.0, 0.0))))

    def check(scan: int, seq: int) -> list[object]:
        nonlocal state
        off = (0.5 * scan, 0.5, 0.0)  # half a metre off: worth correcting
        state, out = sup.step(state, Envelope("s", "robot", seq, 10 * 10**9, SlamPose(
            scan, off, off, np.eye(3) * 1e-4, 10.0, True)))
        return list(out)

    assert check(2, 0) == []  # late: the robot is further on
    out = check(5, 1)
    assert len(out) == 1 and isinstance(out[0], Intervention)


@pytest.mark.parametrize("ros1", [False, True], ids=["rosbag2", "rosbag1"])
def test_a_ros_bag_plays_alone_and_with_its_truth_topic_to_the_supervisor(
        small_log: Path, tmp_path: Path, ros1: bool) -> None:
    """A bag (ROS 2, or a ROS 1 .bag file) is read with its /scan and /odom; without a
    truth topic the simulated supervisor has no reference to answer from, with one
    (`--truth-topic`) it answers from it and the summary holds the ATE with and without
    JISA."""
    from tests.slam.test_rosbag import bag_of_log

    bag = bag_of_log(read_carmen(small_log), tmp_path / ("bag.bag" if ros1 else "bag"),
                     ros1=ros1)
    with pytest.raises(LogError, match="no reference trajectory"):
        slam_log_scenario("jisa", bag)
    sc = slam_log_scenario("autonomous", bag, 12, particles=10)
    res = run_in_process(sc, 0)
    assert res.reason == "done"
    s = sc.summarize["slam"](res.events)
    assert s["log"]["scans"] == 12 and s["ate_rmse_m"] is None
    assert s["log"]["reference_trajectory"] is False and s["errors"] == 0
    read = read_log(bag, truth_topic="/truth")
    assert read.reading is not None
    assert read.reading["format"] == ("rosbag1" if ros1 else "rosbag2")
    sc = slam_log_scenario("jisa", bag, 12, particles=10, robot=ASKING, read=read)
    res = run_in_process(sc, 0)
    assert res.reason == "done"
    s = sc.summarize["slam"](res.events)
    assert s["log"]["reference_trajectory"] is True and s["requests"]
    assert s["log"]["reading"]["format"] == read.reading["format"]  # from the hello
    assert s["ate_rmse_m"] is not None and s["autonomous"]["ate_rmse_m"] is not None


def _bag(path: Path, ranges: list[np.ndarray]) -> Path:
    from tests.slam.test_rosbag import small_bag

    return small_bag(path, scans=[(10**9 + k * 10**9 // 2, r) for k, r in enumerate(ranges)])


@pytest.mark.parametrize(("make", "args", "message"), [
    (lambda p: _bag(p, [np.full(181, 3.0), np.full(91, 3.0)]), [],
     "do not share one evenly spaced set of beam angles"),
    (lambda p: _bag(p, [np.full(181, 3.0)]), [],
     "1 scan(s) on /scan within the odometry's time span; a session needs at least 2"),
    (lambda p: _bag(p, [np.full(181, np.nan)] * 3), [], "holds a single finite range"),
    (lambda p: _bag(p, [np.full(181, 3.0)] * 3), ["--truth-topic", "/gt"], "no topic /gt"),
    (lambda p: _bag(p, [np.full(181, 3.0)] * 3), ["--odom-topic", " "],
     "--odom-topic must name a topic"),
    (lambda p: sim_log(p.with_suffix(".log.gz"), 40), ["--scan-topic", "/s"],
     "--scan-topic: for a ROS bag, not for"),
])
def test_a_bag_that_cannot_play_is_one_line_and_exit_2(tmp_path: Path, make: Any,
                                                        args: list[str], message: str) -> None:
    path = make(tmp_path / "b")
    _refused_in_one_line(tmp_path, ["--scenario", "slam-log-autonomous", "--log", str(path),
                                    *args], message)


def test_topic_options_need_a_log(tmp_path: Path) -> None:
    res = runner.invoke(app, ["launch", "--scenario", "slam", "--truth-topic", "/gt",
                              "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "are for --log BAG" in res.stderr, res.output


def test_answers_that_approve_leave_the_robot_as_it_would_be_alone(small_log: Path) -> None:
    """Keeping the scans while waiting, holding the update and filtering the kept scans
    after an approval change nothing: the trajectory is the lone robot's, bit for bit."""
    approving = {**SLOW, "approve_tol_m": 100.0, "approve_tol_deg": 360.0}
    jisa = slam_log_scenario("jisa", small_log, particles=10, robot=ASKING,
                             supervisor=approving)
    alone = slam_log_scenario("autonomous", small_log, particles=10, robot=ASKING)

    def trajectory(events: list[Envelope]) -> SlamTrajectory:
        return next(e.body for e in events if isinstance(e.body, SlamTrajectory))

    ev = run_in_process(jisa, 6).events
    assert sum(isinstance(e.body, HelpRequest) and e.source == "robot" for e in ev) >= 3
    a, b = trajectory(ev), trajectory(run_in_process(alone, 6).events)
    assert np.array_equal(a.scans, b.scans) and np.array_equal(a.poses, b.poses)


def test_the_end_of_the_log_waits_for_the_answer_and_the_kept_scans(small_log: Path) -> None:
    """An answer that comes after the log (8 scans, 14 s) has ended, 15 s after the
    request (within the coordinator's 20 s before it takes the supervisor to be away):
    the robot finishes only once it has filtered every scan kept meanwhile."""
    late = {**SLOW, "latency_min_s": 15.0, "latency_mean_s": 15.0}
    sc = slam_log_scenario("jisa", small_log, 8, particles=10, robot=ASKING, supervisor=late)
    ev = run_in_process(sc, 2).events
    end = max(e.stamp_ns for e in _world(ev, SlamFinished))
    first_answer = min(e.stamp_ns for e in ev if isinstance(e.body, HelpResponse))
    assert first_answer > end  # the log was over before the first answer
    traj = next((e for e in ev if isinstance(e.body, SlamTrajectory)), None)
    assert traj is not None and traj.stamp_ns >= first_answer
    assert traj.body.scans.tolist() == list(range(8))  # type: ignore[attr-defined]


# ------------------------------------------------------------------ --robot KEY=VALUE
@pytest.mark.parametrize(("args", "message"), [
    (["--robot", "degenerate_travel_m"], "--robot takes KEY=VALUE"),
    (["--robot", "degenerate_travel_m=x"], "'x' is not a JSON value"),
    (["--robot", "world=1"], "--robot world: not a key a session may set; settable: "),
    (["--robot", 'filter={"nope": 1}'], "filter: unknown or not settable field(s) ['nope']"),
    (["--robot", "particles=0"], "particles must be a whole number >= 1, not 0"),
    (["--robot", "particles=2.7"], "particles must be a whole number >= 1, not 2.7"),
    (["--robot", "correction_sigma=[0.05, 0.05]"], "correction_sigma must be three numbers"),
    (["--robot", "r_th=NaN"], "r_th must be a number >= 0, not nan"),
    (["--robot", "hold_update=1"], "hold_update must be true or false, not 1"),
    (["--robot", "filter=3"], "filter must be an object of SlamConfig fields, not 3"),
    (["--robot", 'filter={"lskip": -1}'], "lskip must be >= 0"),
])
def test_a_bad_robot_option_is_one_line_and_exit_2(tmp_path: Path, args: list[str],
                                                   message: str) -> None:
    _refused_in_one_line(tmp_path, ["--scenario", "slam", *args], message)


def test_robot_options_merge_the_filter_with_the_scenarios() -> None:
    """`filter` entries add up, over repeats and over the scenario's own."""
    import dataclasses

    from coordinator.cli.session import _with_robot_options
    from coordinator.session.scenarios import get_scenario

    sc = get_scenario("slam")
    sc = dataclasses.replace(sc, agents=tuple(
        dataclasses.replace(a, config={**a.config, "filter": {"lskip": 1, "lstep": 0.04}})
        if a.kind == "robot" else a for a in sc.agents))
    out = _with_robot_options(sc, ['filter={"graze_margin": 1}', 'filter={"lstep": 0.03}',
                                   "degenerate_travel_m=15"])
    (robot,) = [a for a in out.agents if a.kind == "robot"]
    assert robot.config["filter"] == {"lskip": 1, "lstep": 0.03, "graze_margin": 1}
    assert robot.config["degenerate_travel_m"] == 15
    assert [a.config for a in out.agents if a.kind != "robot"] == \
        [a.config for a in sc.agents if a.kind != "robot"]


def test_a_benchmarks_robot_is_its_flags_then_its_set_fields_then_its_robot_keys() -> None:
    from coordinator.session.slam_experiment import benchmark_robot, set_options

    assert benchmark_robot(None, {}, []) is None  # the agent's defaults, as recorded
    flags = {"filter": {"line_refine": False, "lstep": 0.05}}
    got = benchmark_robot(flags, set_options(["lstep=0.03", "graze_margin=1"]),
                          ['filter={"lskip": 1}', "degenerate_travel_m=15"])
    assert got == {"filter": {"line_refine": False, "lstep": 0.03, "graze_margin": 1,
                              "lskip": 1}, "degenerate_travel_m": 15}
    assert flags == {"filter": {"line_refine": False, "lstep": 0.05}}  # not changed
    with pytest.raises(ValueError, match="--robot nosuch: not a key a session may set"):
        benchmark_robot(None, {}, ["nosuch=1"])


def test_robot_options_need_a_slam_robot(tmp_path: Path) -> None:
    res = runner.invoke(app, ["launch", "--scenario", "puzzle", "--robot", "r_th=0.5",
                              "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "has no SLAM robot" in res.stderr, res.output


@pytest.mark.parametrize(("args", "said"), [
    (["--scenario", "puzzle", "--sim-supervisor", "judge=\"aligned\""],
     "has no simulated SLAM supervisor"),
    (["--scenario", "slam-loop", "--sim-supervisor", "judgement=\"aligned\""],
     "--sim-supervisor judgement: not a key of the simulated supervisor's behaviour"),
    (["--scenario", "slam-loop", "--sim-supervisor", "judge=\"oracle\""],
     "judge must be one of truth, map, aligned, not 'oracle'"),
    (["--scenario", "slam-loop", "--sim-supervisor", "judge=aligned"],
     "is not a JSON value"),
    (["--scenario", "slam-loop", "--supervisor", "console", "--sim-supervisor",
      "judge=\"aligned\""], "not with --supervisor console"),
])
def test_sim_supervisor_options_are_checked_before_anything_starts(
        args: list[str], said: str, tmp_path: Path) -> None:
    res = runner.invoke(app, ["launch", *args, "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and said in res.stderr, res.output
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_sim_supervisor_options_reach_only_the_simulated_supervisor() -> None:
    from coordinator.cli.session import _with_sim_supervisor
    from coordinator.session.scenarios import get_scenario

    sc = get_scenario("full")
    out = _with_sim_supervisor(sc, ['judge="aligned"', "pose_check_s=0"])
    (sup,) = [a for a in out.agents if a.kind == "slam-supervisor"]
    assert sup.config["judge"] == "aligned" and sup.config["pose_check_s"] == 0
    # the puzzle keys the full session gives its supervisor are kept
    (before,) = [a for a in sc.agents if a.kind == "slam-supervisor"]
    assert {k: v for k, v in sup.config.items() if k not in ("judge", "pose_check_s")} == \
        before.config
    assert [a.config for a in out.agents if a.kind != "slam-supervisor"] == \
        [a.config for a in sc.agents if a.kind != "slam-supervisor"]


@pytest.mark.integration
def test_robot_options_reach_the_recorded_robot(small_log: Path, tmp_path: Path) -> None:
    """`--robot` sets the robot's config as recorded in its hello (the degeneracy
    trigger, a filter field merged with the scenario's), and the session replays."""
    from bus_schema.events import AgentHello

    out = tmp_path / "run"
    res = runner.invoke(app, [
        "launch", "--scenario", "slam-log-autonomous", "--log", str(small_log),
        "--log-scans", "8", "--robot", "degenerate_travel_m=5", "--robot",
        'filter={"graze_margin": 1}', "--robot", "particles=5", "--out", str(out)])
    assert res.exit_code == 0, res.output
    hello = next(e.body for e in read_envelopes(out / "session.mcap")
                 if isinstance(e.body, AgentHello) and e.source == "robot")
    assert hello.config["degenerate_travel_m"] == 5 and hello.config["particles"] == 5
    assert hello.config["filter"]["graze_margin"] == 1
    assert verify(out / "session.mcap").ok


@pytest.mark.integration
def test_sim_supervisor_options_reach_the_recorded_supervisor(small_log: Path,
                                                              tmp_path: Path) -> None:
    """`--sim-supervisor` sets the simulated supervisor's behaviour as recorded in its
    hello, and the session replays with it."""
    from bus_schema.events import AgentHello

    out = tmp_path / "run"
    res = runner.invoke(app, [
        "launch", "--scenario", "slam-log", "--log", str(small_log), "--log-scans", "8",
        "--robot", "particles=5", "--sim-supervisor", 'judge="aligned"',
        "--sim-supervisor", "latency_mean_s=1.0", "--out", str(out)])
    assert res.exit_code == 0, res.output
    hello = next(e.body for e in read_envelopes(out / "session.mcap")
                 if isinstance(e.body, AgentHello) and e.source == "supervisor")
    assert hello.config["judge"] == "aligned" and hello.config["latency_mean_s"] == 1.0
    assert verify(out / "session.mcap").ok


def test_a_bags_notes_are_said_once_it_will_play(tmp_path: Path) -> None:
    """What the bag's reader noted (here: no /tf_static, so a zero laser offset) is said
    on stderr when the session starts; a refusal, even one found after the log was
    read, stays one line."""
    from coordinator.cli.session import _log_scenario

    bag = _bag(tmp_path / "b", [np.full(181, 3.0)] * 3)
    sc, notes = _log_scenario("slam-log-autonomous", bag, None, "sim")
    assert sc.name == "slam-log-autonomous"
    assert any("no /tf_static transform" in n for n in notes)
    for args, message in ((["--scenario", "slam-log"], "no reference trajectory"),
                          (["--scenario", "slam-log-autonomous", "--robot", "particles=0"],
                           "particles must be a whole number >= 1"),
                          (["--scenario", "slam-log-autonomous", "--seed", "-1"],
                           "--seed must be >= 0")):
        _refused_in_one_line(tmp_path, [*args, "--log", str(bag)], message)


@pytest.mark.integration
def test_a_bag_session_says_its_notes_and_records(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "b", [np.full(181, 3.0 + 0.1 * k) for k in range(4)])
    res = runner.invoke(app, ["launch", "--scenario", "slam-log-autonomous", "--log",
                              str(bag), "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    assert "note: no /tf_static transform from the base frame" in res.stderr
    assert verify(tmp_path / "run" / "session.mcap").ok
    reading = json.loads((tmp_path / "run" / "summary.json").read_text())["slam"]["log"][
        "reading"]  # how the bag was read, from the world's recorded hello
    assert reading == {"format": "rosbag2", "scan_topic": "/scan", "odom_topic": "/odom",
                       "truth_topic": None, "base_frame": "base_link", "laser_frame": "laser",
                       "laser_offset": [0.0, 0.0, 0.0], "laser_offset_source": "none",
                       "laser_mirrored": False}


@pytest.mark.integration
def test_the_robot_learns_its_supervisors_answers_across_sessions(small_log: Path,
                                                                 tmp_path: Path) -> None:
    """`--profile`: the robot starts from the file, scales its N_eff threshold by the
    answers as they come (each request's threshold is the one the answers before it
    give), the file written back holds them, and the session replays."""
    from agents.interaction.profile import AnswerProfile, threshold_scale
    from bus_schema.events import AgentHello
    from recorder.profile_fold import learned_profile

    profile = tmp_path / "alice.json"
    out = tmp_path / "run"
    res = runner.invoke(app, [
        "launch", "--scenario", "slam-log", "--log", str(small_log), "--log-scans", "16",
        # r_th 5: the robot asks at every update it may until the scale falls below 1/5
        "--robot", "r_th=5", "--robot", "cooldown_updates=2", "--profile", str(profile),
        "--out", str(out)])
    assert res.exit_code == 0, res.output
    events = read_envelopes(out / "session.mcap")
    hello = next(e.body for e in events
                 if isinstance(e.body, AgentHello) and e.source == "robot")
    assert hello.config["learn_from_answers"] is True
    asked = [e.body for e in events if e.source == "robot" and isinstance(e.body, HelpRequest)
             and e.body.task == "pose_estimation"]
    assert len(asked) >= 3
    for k, request in enumerate(asked):
        # the answers to the requests before this one, folded as the file is
        earlier = {r.request_id for r in asked[:k]}
        before = [e for e in events if not isinstance(e.body, HelpResponse)
                  or e.body.request_id in earlier]
        scale = threshold_scale(learned_profile(before, AnswerProfile("alice")),
                                "pose_estimation")
        assert request.sc_threshold == round(5 * scale, 6)
    assert len({r.sc_threshold for r in asked}) > 1  # it did learn
    written = json.loads(profile.read_text())
    assert written["tasks"]["pose_estimation"]["asked"] > 0
    assert verify(out / "session.mcap").ok


def test_a_profile_and_a_robot_told_not_to_learn_contradict(small_log: Path,
                                                           tmp_path: Path) -> None:
    _refused_in_one_line(tmp_path, [
        "--scenario", "slam-log", "--log", str(small_log), "--robot",
        "learn_from_answers=false", "--profile", str(tmp_path / "p.json")],
        "contradicts learn_from_answers=false")
    assert not (tmp_path / "p.json").exists()
