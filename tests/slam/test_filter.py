"""The RBPF as a reducer: scan matching, determinism, deltas, pose injection, real log."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.robot import metrics
from agents.robot.config import SlamConfig
from agents.robot.events import LaserScan, MapDelta, PoseCorrection, PoseEstimate
from agents.robot.rbpf import RBPF, draw_scan
from agents.robot.scan_matcher import Beams, KernelField, optimize
from agents.sim.carmen import build_log, parse_lines
from agents.sim.lidar import Lidar
from agents.sim.scenarios import arena, simulate
from coordinator.session import slam_experiment as experiment


def _mapped_filter(pose: np.ndarray, climb_free_test: bool = True) -> tuple[RBPF, Lidar]:
    world = arena().world
    lidar = Lidar(max_range=10.1, range_noise_std=0.0)
    slam = RBPF(SlamConfig(particles=1, climb_free_test=climb_free_test), seed=0,
                initial_pose=tuple(pose))
    ranges = lidar.scan(world, pose, np.random.default_rng(0))
    slam.step(LaserScan(0, ranges, lidar.angles, pose))
    return slam, lidar


@pytest.mark.parametrize(("climb_free_test", "floor"), [(True, 0.65), (False, 0.8)])
def test_scan_matching_recovers_a_known_offset(climb_free_test: bool, floor: float) -> None:
    """From 20 starts up to 12 cm and 3 degrees off (seeded), the hill climb finds the
    pose of a scan taken 0.3 m on in a one-scan map; a hill climb can stop on a local
    maximum, so most (not all) starts must get there (14 of 20 with the free-cell test
    in the climb, 18 without)."""
    true_pose = np.array([4.0, 2.5, 0.3])
    slam, lidar = _mapped_filter(true_pose, climb_free_test)
    world = arena().world
    moved = true_pose + np.array([0.3, 0.1, 0.05])
    ranges = lidar.scan(world, moved, np.random.default_rng(1))
    beams = Beams.from_scan(ranges, lidar.angles, slam.config)
    offsets = np.random.default_rng(0).uniform(-1, 1, (20, 3)) * np.array([0.12, 0.12, 0.05])
    found, _ = optimize(KernelField.of(slam.maps, slam.config), moved[None, :] + offsets,
                        beams, slam.config, particles=np.zeros(20, dtype=np.int64))
    err = np.hypot(*(found[:, :2] - moved[:2]).T)
    recovered = (err < 0.03) & (np.abs(found[:, 2] - moved[2]) < 0.015)
    assert recovered.mean() >= floor
    assert np.median(err) < 0.025
    assert np.median(np.hypot(*offsets[:, :2].T)) > 0.08  # it really had to move


def _run(seed: int, n_scans: int = 120) -> tuple[RBPF, list[MapDelta]]:
    run = simulate(arena(), "C", seed=0, max_scans=n_scans)
    slam = RBPF(SlamConfig(particles=8), seed=seed, initial_pose=tuple(run.ground_truth[0]))
    deltas: list[MapDelta] = []
    for scan in run.scans:
        deltas += [o for o in slam.step(scan) if isinstance(o, MapDelta)]
    return slam, deltas


def test_same_seed_same_map_bit_for_bit_and_deltas_fold_to_it() -> None:
    a, deltas = _run(seed=7)
    b, _ = _run(seed=7)
    c, _ = _run(seed=8)
    assert a.updates > 5
    for name in ("data", "field", "mean", "hits"):
        for i in range(a.maps.n):
            assert np.array_equal(a.maps.layer(name, i), b.maps.layer(name, i)), (name, i)
    assert a.digest() == b.digest()
    assert np.array_equal(a.poses, b.poses)
    assert a.digest() != c.digest()
    # Folding the deltas (keyframes + changed cells) gives the best particle's map.
    grid = None
    for d in deltas:
        grid = d.apply(grid)
    assert grid is not None and np.array_equal(grid, a.best_occupancy())
    assert deltas[0].keyframe and any(not d.keyframe for d in deltas)
    assert all(len(d.index) < d.geometry.rows * d.geometry.cols for d in deltas
               if not d.keyframe)


def test_updates_only_after_linear_or_angular_motion() -> None:
    pose = np.array([4.0, 2.5, 0.0])
    slam, lidar = _mapped_filter(pose)
    ranges = lidar.scan(arena().world, pose, np.random.default_rng(2))
    out = slam.step(LaserScan(1, ranges, lidar.angles, pose + np.array([0.2, 0, 0])))
    assert isinstance(out[0], PoseEstimate) and not out[0].updated and len(out) == 1
    out = slam.step(LaserScan(2, ranges, lidar.angles, pose + np.array([0.2, 0, 0.6])))
    assert out[0].updated and isinstance(out[1], MapDelta)


def test_pose_injection_draws_around_the_human_pose_and_rescores() -> None:
    run = simulate(arena(), "C", seed=0, max_scans=100)
    slam = RBPF(SlamConfig(particles=20), seed=3, initial_pose=tuple(run.ground_truth[0]))
    for scan in run.scans:
        slam.step(scan)
    # The last full update happened at some scan; its truth is what the human gives.
    truth = run.ground_truth[-1]
    mu = truth + np.array([0.08, -0.05, 0.02])
    sigma = np.diag([0.05**2, 0.05**2, np.radians(2) ** 2])
    out = slam.step(PoseCorrection(5, mu, sigma))
    est = out[0]
    assert isinstance(est, PoseEstimate) and est.corrected
    assert 1.0 <= est.n_eff <= 20.0
    spread = np.sqrt(np.diag(est.covariance))
    assert spread[0] < 0.2 and spread[1] < 0.2
    assert np.hypot(*(est.mean[:2] - mu[:2])) < 0.2
    with pytest.raises(ValueError):
        PoseCorrection(6, [0.0, np.nan, 0.0], sigma)
    with pytest.raises(ValueError):
        PoseCorrection(6, mu, -np.eye(3))


def test_an_unasked_correction_publishes_the_supervisors_pose_until_the_next_update() -> None:
    from agents.robot.motion_model import compose, relative_motion

    run = simulate(arena(), "C", seed=0, max_scans=140)
    slam = RBPF(SlamConfig(particles=20), seed=3, initial_pose=tuple(run.ground_truth[0]))
    for scan in run.scans[:100]:
        slam.step(scan)
    mu = run.ground_truth[99] + np.array([0.08, -0.05, 0.02])
    sigma = np.diag([0.05**2, 0.05**2, np.radians(2) ** 2])
    est = slam.step(PoseCorrection(5, mu, sigma))[0]
    assert isinstance(est, PoseEstimate) and est.corrected
    # The supervisor's pose itself, not one draw from its uncertainty; the cloud
    # still spreads over it.
    np.testing.assert_array_equal(est.pose, mu)
    assert np.all(np.sqrt(np.diag(est.covariance))[:2] > 0.01)
    between = 0
    for scan in run.scans[100:]:
        out = [o for o in slam.step(scan) if isinstance(o, PoseEstimate)]
        if out[0].updated:
            break
        moved = relative_motion(run.scans[99].odom, scan.odom)
        np.testing.assert_allclose(out[0].pose, compose(mu[None, :], moved)[0], atol=1e-12)
        between += 1
    else:
        pytest.fail("no full update after the correction")
    assert between > 0


@pytest.mark.parametrize("climb_free_test", [True, False])
def test_hill_climb_from_the_true_pose_without_the_free_test_is_not_pulled_back(
        climb_free_test: bool) -> None:
    """In a map built from the true poses, the climb started at the true pose stays
    when the score has no free-cell test.

    With the test in the score (the default), beams ending just beyond a wall are
    rejected but not those ending as far short of it, which drags every climb about
    3 cm backwards per scan with a forward-looking scanner
    (docs/results/slam-office-logs.md): measured here too, so that the trade-off the
    default makes stays visible.
    """
    run = simulate(arena(), "C", seed=0).subsampled(0.75)
    cfg = SlamConfig(particles=1, climb_free_test=climb_free_test)
    slam = RBPF(cfg, seed=0, initial_pose=tuple(run.ground_truth[0]))
    along = []
    for k, (scan, truth) in enumerate(zip(run.scans, run.ground_truth, strict=True)):
        if k:
            beams = Beams.from_scan(scan.ranges, scan.angles, cfg)
            found, _ = optimize(KernelField.of(slam.maps, cfg), truth[None, :], beams, cfg)
            d = found[0, :2] - truth[:2]
            along.append(d[0] * np.cos(truth[2]) + d[1] * np.sin(truth[2]))
        draw_scan(slam.maps, scan, truth[None, :], cfg)
    assert len(along) > 40
    if climb_free_test:
        assert float(np.mean(along)) < -0.015
        return
    assert abs(float(np.mean(along))) < 0.01
    assert float(np.mean(np.abs(along))) < 0.02


def test_simulated_carmen_log_runs_through_player_and_filter() -> None:
    run = simulate(arena(), "B", seed=1, max_scans=150)
    lasers, odoms = parse_lines(run.carmen_lines(corrected=True), source="sim.log")
    log = build_log(lasers, odoms, noise_seed=2)
    assert log.corrected and log.ground_truth is not None and log.beams == 180
    slam = RBPF(SlamConfig(particles=10), seed=0, initial_pose=tuple(log.ground_truth[0]))
    est = [o.pose for e in log.events() for o in slam.step(e) if isinstance(o, PoseEstimate)]
    gt = log.ground_truth
    assert metrics.ate_rmse(np.array(est), gt) < metrics.ate_rmse(log.odometry_at_scans, gt)


def test_shared_log_beats_odometry_by_a_wide_margin(freiburg_log: Path) -> None:
    res = experiment.run_log(freiburg_log, particles=10, max_scans=140)
    f = res.figures
    assert f["ate_rmse_m"] < 0.25 * f["odom_ate_rmse_m"]
    assert f["rpe10_trans_m"] < 0.7 * f["odom_rpe10_trans_m"]
    # The result carries the trajectory the ATE was taken on, and the truth beside it.
    assert res.trajectory is not None and res.reference is not None
    assert res.trajectory.shape == res.reference.shape == (140, 3)
    assert metrics.ate_rmse(res.trajectory, res.reference) == pytest.approx(f["ate_rmse_m"],
                                                                             abs=5e-5)


def test_benchmark_set_options_take_json_config_fields_and_reject_the_rest() -> None:
    assert experiment.set_options(["sigma=0.0025", " prior_from_between = false"]) == {
        "sigma": 0.0025, "prior_from_between": False}
    for bad in ("nosuch=1", "sigma", "sigma=abc"):
        with pytest.raises(ValueError, match="--set"):
            experiment.set_options([bad])
    # A field the benchmarks also have a flag for: the --set value wins.
    options = experiment.set_options(["climb_free_test=false"])
    assert experiment.config_for(30, None, True, options).climb_free_test is False
    assert experiment.config_for(30, "A", False).climb_free_test is False
