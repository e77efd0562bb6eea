"""The match's two helpers from the motion prior: the climb also started from the
odometry's prediction, and the translation fused with the prior along the axes the
scan leaves flat."""

from __future__ import annotations

import functools

import numpy as np

from agents.robot.config import SlamConfig
from agents.robot.events import LaserScan, PoseApproval, PoseCorrection
from agents.robot.motion_model import compose
from agents.robot.rbpf import RBPF, draw_scan
from agents.robot.scan_matcher import Beams, KernelField, fuse_motion_prior
from agents.sim.lidar import Lidar
from agents.sim.scenarios import arena, scenario
from agents.sim.world import World, box, wall

LIDAR = Lidar(max_range=10.1, range_noise_std=0.0)


def _mapped(world: World, path: np.ndarray, scan_at: np.ndarray) -> tuple[RBPF, Beams]:
    """A one-particle filter whose map holds noiseless scans from the poses of
    ``path`` (drawn at those poses, no matching), and the beams of a scan at
    ``scan_at``."""
    slam = RBPF(SlamConfig(particles=1), seed=0, initial_pose=tuple(path[0]))
    for k, pose in enumerate(path):
        draw_scan(slam.maps, LaserScan(k, LIDAR.scan(world, pose, np.random.default_rng(k)),
                                       LIDAR.angles, pose), pose[None, :], slam.config)
    ranges = LIDAR.scan(world, scan_at, np.random.default_rng(len(path)))
    return slam, Beams.from_scan(ranges, LIDAR.angles, slam.config)


def _fuse(slam: RBPF, beams: Beams, matched: np.ndarray, predicted: np.ndarray,
          std: float = 0.1) -> np.ndarray:
    return fuse_motion_prior(KernelField.of(slam.maps, slam.config), matched[None, :],
                             predicted[None, :], np.full((1, 2), std), beams,
                             slam.config.delta)[0]


def test_along_a_corridor_the_odometry_decides_and_across_it_the_scan() -> None:
    """In a corridor longer than the scanner's range a match 0.2 m on along it fits the
    scan as well as the truth: the fused pose takes the prediction's position along
    the corridor. Across it the walls pin the pose: a prediction 0.15 m to the side
    moves the fused pose by under a centimetre."""
    corridor = World((wall(-40.0, 1.2, 40.0, 1.2), wall(-40.0, -1.2, 40.0, -1.2)), "corridor")
    truth = np.array([0.0, 0.0, 0.0])
    path = np.array([[x, 0.0, 0.0] for x in np.arange(-4.0, 4.01, 0.1)])
    slam, beams = _mapped(corridor, path, truth)
    fused = _fuse(slam, beams, truth + np.array([0.2, 0.0, 0.0]),
                  truth + np.array([0.03, 0.0, 0.0]))
    assert abs(fused[0] - 0.03) < 0.01
    assert fused[2] == 0.0
    agreed = _fuse(slam, beams, truth, truth)
    aside = _fuse(slam, beams, truth, truth + np.array([0.0, 0.15, 0.0]))
    assert abs(aside[1] - agreed[1]) < 0.01
    # The parabola's vertex across the corridor (the walls lie on cell edges): 2.5 cm
    # from the match. (Not "within a cell": the vertex is clipped to that, so it could
    # not fail.)
    assert abs(agreed[1]) < 0.03


def test_in_a_room_the_scan_keeps_its_match() -> None:
    """Where the scan pins both axes (a room with a box in it), a prediction 0.2 m off
    moves the fused pose by under a centimetre from where a prediction at the match
    puts it, and that is within a centimetre of the truth."""
    room = World((wall(-3.0, -2.0, 3.0, -2.0), wall(3.0, -2.0, 3.0, 2.0),
                  wall(3.0, 2.0, -3.0, 2.0), wall(-3.0, 2.0, -3.0, -2.0),
                  box(1.0, 0.5, 1.4, 0.9)), "room")
    truth = np.array([-0.5, -0.3, 0.4])
    slam, beams = _mapped(room, truth[None, :], truth)
    agreed = _fuse(slam, beams, truth, truth)
    off = _fuse(slam, beams, truth, truth + np.array([0.2, -0.2, 0.0]))
    assert np.hypot(*(off[:2] - agreed[:2])) < 0.01
    assert np.hypot(*(agreed[:2] - truth[:2])) < 0.01


def _matched_after_one_move(climb_from_odometry: bool) -> np.ndarray:
    """Every particle's distance from the pose after a full update 1.08 m on in the
    arena, with exact odometry (metres, plus 5 m per radian of heading error): the
    motion model's draw is GMapping's, sigma 0.11 m and 0.25 rad here."""
    world = arena().world
    p0, p1 = np.array([4.0, 2.5, 0.3]), np.array([5.0, 2.9, 0.45])
    cfg = SlamConfig(particles=30, climb_from_odometry=climb_from_odometry,
                     fuse_motion_prior=False)
    slam = RBPF(cfg, seed=4, initial_pose=tuple(p0))
    for k, pose in enumerate((p0, p1)):
        ranges = LIDAR.scan(world, pose, np.random.default_rng(k))
        slam.step(LaserScan(k, ranges, LIDAR.angles, pose))
    assert slam.updates == 1
    return np.hypot(*(slam.update_poses[:, :2] - p1[:2]).T) + np.abs(
        slam.update_poses[:, 2] - p1[2]) * 5.0


def test_the_climb_from_the_odometry_catches_draws_outside_the_capture_range() -> None:
    """Drawn that far off, a third of the climbs end on a local maximum (10 of 30
    more than 0.1 off); started from the odometry's prediction too, every particle
    ends within 6 cm (or a fraction of a degree) of the pose."""
    drawn_only = _matched_after_one_move(False)
    both = _matched_after_one_move(True)
    assert np.count_nonzero(drawn_only > 0.1) >= 5
    assert np.all(both < 0.06)



@functools.cache
def _loop_world() -> World:
    return scenario("loop").world


LOOP_LIDAR = Lidar(beams=180, max_range=80.0, range_noise_std=0.0, no_return=81.91)


def _corridor_scan(k: int, ask_below: float = 0.0) -> LaserScan:
    """Scan ``k`` in the loop world's first corridor: the robot 1.1 m on per scan, its
    odometry 10 % short (0.99 m: just under ``linear_update``, so every other scan is
    a scan between full updates, matched, and the update falls due at the next)."""
    truth = np.array([3.1 + 1.1 * k, 0.0, 0.0])
    odom = np.array([3.1 + 0.99 * k, 0.0, 0.0])
    return LaserScan(k, LOOP_LIDAR.scan(_loop_world(), truth, np.random.default_rng(k)),
                     LOOP_LIDAR.angles, odom, ask_below=ask_below)


def _corridor_update(prior_from_between: bool, seed: int, weak_search: bool = False
                     ) -> float:
    """Along-track error (m) of a one-particle filter's first full update (scan 2,
    0.22 m short by odometry from the last full update, 0.11 m from the scan between)."""
    slam = RBPF(SlamConfig(particles=1, prior_from_between=prior_from_between,
                           weak_search=weak_search), seed=seed, initial_pose=(3.1, 0.0, 0.0))
    for k in range(3):
        slam.step(_corridor_scan(k))
    assert slam.memory.between_matched == 1 and slam.memory.updates == 1
    return float(slam.poses[0, 0] - (3.1 + 2.2))


def test_the_scan_matched_between_updates_recentres_the_next_motion_prior() -> None:
    """From the last full update the odometry puts the update 0.22 m short, outside
    the one-cell kernel's capture range: the climb mostly stays short of the truth
    (in a few draws the drawn pose falls near it). The scan between, 0.11 m short by
    odometry, is matched; from its pose the prior of the update is 0.11 m short and
    the match finds the truth in every draw. With the search along the weak direction
    (``weak_search``, the default; off in the helper) the corridor's end wall is found
    from either prior."""
    seeds = range(8)
    assert all(abs(_corridor_update(True, s)) < 0.03 for s in seeds)
    assert float(np.mean([_corridor_update(False, s) for s in seeds])) < -0.15
    assert all(abs(_corridor_update(False, s, weak_search=True)) < 0.01 for s in seeds)


def test_the_between_prior_is_dropped_when_the_reference_poses_change_and_follows_resampling(
) -> None:
    """The poses at the last scan matched between updates are dropped by every full
    update, hold and correction (the next prior must start from the new poses), are
    not used after an unasked correction (matched in maps that still hold the last
    scan at the overruled pose, so the correction is the prior), and are reordered
    with the particles when a held update is approved and resampled (scans between a
    hold and its approval are matched from the held poses)."""
    slam = RBPF(SlamConfig(particles=5, resample_threshold=1.0), seed=0,
                initial_pose=(3.1, 0.0, 0.0))
    m = slam.memory
    sigma = np.diag([1e-4, 1e-4, 1e-6])

    def correct(k: int) -> None:
        slam.step(PoseCorrection(k, np.array([3.1 + 1.1 * k, 0.0, 0.0]), sigma))

    slam.step(_corridor_scan(0))
    slam.step(_corridor_scan(1))
    assert m.between is not None and m.updates == 0
    slam.step(_corridor_scan(2))
    assert m.between is None and m.updates == 1  # a full update
    slam.step(_corridor_scan(3))
    assert m.between is not None
    correct(3)
    assert m.between is None and m.held is None  # an unasked correction
    slam.step(_corridor_scan(4))
    correct(4)  # right after a full update: the next scan is a scan between
    slam.step(_corridor_scan(5))
    assert m.between is not None and m.prior is not None
    mean, _ = slam._motion_prior()
    np.testing.assert_array_equal(mean, compose(slam.update_poses, slam._since_update()))
    slam.step(_corridor_scan(6))
    assert m.prior is None and m.between is None
    slam.step(_corridor_scan(7))
    slam.step(_corridor_scan(8, ask_below=1.0))
    assert m.held is not None and m.between is None  # a hold
    slam.step(_corridor_scan(9))
    assert m.between is not None
    # The particles here descend from one (every update resampled), so their poses
    # at the scan between are alike: mark them, and weight two of them up, so that
    # the order after resampling shows.
    marked = np.arange(15.0).reshape(5, 3)
    m.between = (marked, m.between[1])
    slam.log_weights = np.array([0.0, -1e4, 0.0, -1e4, -1e4])
    nodes, resamples = slam.node_of.copy(), m.resamples
    slam.step(PoseApproval(9))
    assert m.resamples == resamples + 1 and m.between is not None
    order = [int(np.flatnonzero(nodes == node)[0]) for node in slam.node_of]
    assert sorted(set(order)) == [0, 2]
    np.testing.assert_array_equal(m.between[0], marked[order])
    slam.step(_corridor_scan(10, ask_below=1.0))
    slam.step(_corridor_scan(11))
    assert m.held is not None and m.between is not None
    correct(11)
    assert m.held is None and m.between is None  # a correction that resolves a hold
