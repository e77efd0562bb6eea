"""Per-cell mean hit position, matching between full updates, the trajectory tree."""

from __future__ import annotations

import numpy as np
import pytest

from agents.robot import metrics
from agents.robot.config import SlamConfig
from agents.robot.events import LaserScan, PoseEstimate
from agents.robot.grid import GridGeometry, ParticleMaps
from agents.robot.rbpf import RBPF
from agents.robot.scan_matcher import Beams, KernelField
from agents.sim.lidar import Lidar
from agents.sim.scenarios import arena, simulate


def _one_hit(maps: ParticleMaps, x: float, y: float) -> None:
    g = maps.geometry
    end = g.to_cells(np.array([[[x, y]]]))
    maps.integrate(np.array([[0, 0]]), end, np.array([[True]]), 0.85, -0.4, -4.0, 4.0,
                   np.array([[[x, y]]]))


def test_cells_keep_the_mean_of_their_hit_points() -> None:
    maps = ParticleMaps(1, GridGeometry(0.0, 0.0, 0.1, 10, 10))
    _one_hit(maps, 0.512, 0.391)
    mx, my = maps.mean_hit(0)
    assert (mx[3, 5], my[3, 5]) == pytest.approx((0.512, 0.391), abs=0.1 / 256)
    _one_hit(maps, 0.588, 0.331)  # same cell, second scan: the mean of both
    mx, my = maps.mean_hit(0)
    assert (mx[3, 5], my[3, 5]) == pytest.approx((0.55, 0.361), abs=0.1 / 256)
    # A cell never hit reads as its centre.
    assert (mx[0, 0], my[0, 0]) == pytest.approx((0.05, 0.05), abs=0.1 / 256)


def test_score_measures_the_distance_to_the_mean_hit_not_the_cell_centre() -> None:
    cfg = SlamConfig(particles=1, delta=0.1)
    maps = ParticleMaps(1, GridGeometry(0.0, 0.0, 0.1, 40, 40))
    _one_hit(maps, 2.09, 1.51)  # far off the centre (2.05, 1.55) of its cell
    field = KernelField.of(maps, cfg)
    beams = Beams(np.array([[1.0, 0.0]]), np.array([[1.0 - 0.1 * np.sqrt(2), 0.0]]))
    at_mean, ll_mean = field.evaluate(np.array([0]), np.array([[[1.09, 1.51, 0.0]]]), beams,
                                      with_likelihood=True)
    at_centre, _ = field.evaluate(np.array([0]), np.array([[[1.05, 1.55, 0.0]]]), beams)
    assert at_mean[0, 0] == pytest.approx(1.0, abs=1e-3)
    assert ll_mean is not None and ll_mean[0, 0] == pytest.approx(0.0, abs=1e-2)
    d2 = 0.04**2 + 0.04**2
    assert at_centre[0, 0] == pytest.approx(np.exp(-d2 / cfg.sigma), abs=1e-3)


def _between(step_true: np.ndarray, step_odom: np.ndarray) -> tuple[PoseEstimate, np.ndarray,
                                                                     np.ndarray]:
    world = arena().world
    lidar = Lidar(max_range=10.1, range_noise_std=0.0)
    pose = np.array([4.0, 2.5, 0.3])
    slam = RBPF(SlamConfig(particles=4), seed=0, initial_pose=tuple(pose))
    slam.step(LaserScan(0, lidar.scan(world, pose, np.random.default_rng(0)), lidar.angles,
                        pose))
    moved, odom = pose + step_true, pose + step_odom
    out = slam.step(LaserScan(1, lidar.scan(world, moved, np.random.default_rng(1)),
                              lidar.angles, odom))
    est = out[0]
    assert isinstance(est, PoseEstimate) and not est.updated  # below linear/angular update
    assert np.array_equal(slam.trajectory()[-1], est.pose)
    return est, moved, odom


def test_a_scan_far_from_the_previous_one_is_scan_matched_between_updates() -> None:
    # 0.71 m since the previous scan (> half of linear_update): odometry 0.07 m and
    # 0.03 rad off is corrected by matching the best particle.
    est, moved, _ = _between(np.array([0.6, 0.3, 0.05]), np.array([0.54, 0.33, 0.02]))
    assert np.hypot(*(est.pose[:2] - moved[:2])) < 0.03
    assert abs(est.pose[2] - moved[2]) < 0.015


def test_a_scan_close_to_the_previous_one_follows_odometry_between_updates() -> None:
    est, _, odom = _between(np.array([0.3, 0.1, 0.05]), np.array([0.2, 0.15, 0.0]))
    assert np.allclose(est.pose, odom)  # GMapping: the last full update moved by odometry


def test_trajectory_is_each_particles_own_history_through_resampling() -> None:
    run = simulate(arena(), "C", seed=0, max_scans=120)
    slam = RBPF(SlamConfig(particles=8), seed=1, initial_pose=tuple(run.ground_truth[0]))
    online = []
    checked = 0
    for scan in run.scans:
        before = [slam.trajectory(i) for i in range(8)] if slam.scans else []
        out = slam.step(scan)
        online += [o.pose for o in out if isinstance(o, PoseEstimate)]
        if isinstance(out[0], PoseEstimate) and out[0].resampled:
            # After resampling, every particle's history is the history of one parent.
            for i in range(8):
                path = slam.trajectory(i)
                assert path.shape == (slam.scans, 3)
                assert np.array_equal(path[-1], slam.poses[i])
                assert any(np.array_equal(path[:-1], old) for old in before)
            checked += 1
    assert checked > 0
    assert np.array_equal(slam.trajectory(3)[0], run.ground_truth[0])
    best = slam.trajectory()
    assert np.array_equal(best[-1], online[-1])
    assert metrics.ate_rmse(best, run.ground_truth) < 0.1


def test_resampling_copies_the_written_window_and_gives_whole_equal_maps() -> None:
    run = simulate(arena(), "C", seed=0, max_scans=60)
    slam = RBPF(SlamConfig(particles=6), seed=2, initial_pose=tuple(run.ground_truth[0]))
    for scan in run.scans:
        slam.step(scan)
    maps = slam.maps
    assert maps.written is not None
    r0, r1, c0, c1 = maps.written
    g = maps.geometry
    assert (r1 - r0) * (c1 - c0) < g.rows * g.cols  # the window is smaller than the grid
    before = {name: getattr(maps, name)[maps.slot_of].copy()
              for name in ("data", "field", "mean", "hits")}
    idx = np.array([4, 4, 4, 1, 0, 1])
    maps.resample(idx)
    for name, old in before.items():
        now = getattr(maps, name)[maps.slot_of]
        assert np.array_equal(now, old[idx]), name
