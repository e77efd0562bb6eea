"""The RBPF as a reducer: scan matching, determinism, deltas, pose injection, real log."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.robot import experiment, metrics
from agents.robot.config import SlamConfig
from agents.robot.events import LaserScan, MapDelta, PoseCorrection, PoseEstimate
from agents.robot.rbpf import RBPF
from agents.robot.scan_matcher import Beams, KernelField, optimize
from agents.sim.carmen import build_log, parse_lines
from agents.sim.lidar import Lidar
from agents.sim.scenarios import arena, simulate


def _mapped_filter(pose: np.ndarray) -> tuple[RBPF, Lidar]:
    world = arena().world
    lidar = Lidar(max_range=10.1, range_noise_std=0.0)
    slam = RBPF(SlamConfig(particles=1), seed=0, initial_pose=tuple(pose))
    ranges = lidar.scan(world, pose, np.random.default_rng(0))
    slam.step(LaserScan(0, ranges, lidar.angles, pose))
    return slam, lidar


@pytest.mark.parametrize("offset", [(0.12, -0.08, 0.04), (-0.1, 0.1, -0.05)])
def test_scan_matching_recovers_a_known_offset(offset: tuple[float, float, float]) -> None:
    true_pose = np.array([4.0, 2.5, 0.3])
    slam, lidar = _mapped_filter(true_pose)
    world = arena().world
    moved = true_pose + np.array([0.3, 0.1, 0.05])
    ranges = lidar.scan(world, moved, np.random.default_rng(1))
    beams = Beams.from_scan(ranges, lidar.angles, slam.config)
    start = (moved + np.array(offset))[None, :]
    found, _ = optimize(KernelField.of(slam.maps, slam.config), start, beams, slam.config)
    assert np.hypot(*(found[0, :2] - moved[:2])) < 0.03
    assert abs(found[0, 2] - moved[2]) < min(0.015, 0.3 * abs(offset[2]))
    assert np.hypot(*(start[0, :2] - moved[:2])) > 0.1  # it really had to move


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
