"""The line refinement (``SlamConfig.line_refine``): normals from the scan itself, the
Gauss-Newton pull along them, and the fusion with the motion prior by its
information."""

from __future__ import annotations

import numpy as np
import pytest

from agents.robot.config import SlamConfig
from agents.robot.events import LaserScan, PoseEstimate
from agents.robot.rbpf import RBPF, draw_scan
from agents.robot.scan_matcher import (
    Beams,
    KernelField,
    fuse_information,
    refine_lines,
    scan_normals,
)
from agents.sim.lidar import Lidar
from agents.sim.world import World, box, wall

LIDAR = Lidar(max_range=10.1, range_noise_std=0.0)
# Misses read 10.1 m: past max_range, so they clear and do not mark (no phantom arc).
CFG = SlamConfig(particles=1, line_refine=True, max_range=10.0, max_urange=10.0)
ROOM = World((wall(-3.0, -2.0, 3.0, -2.0), wall(3.0, -2.0, 3.0, 2.0),
              wall(3.0, 2.0, -3.0, 2.0), wall(-3.0, 2.0, -3.0, -2.0),
              box(1.0, 0.5, 1.4, 0.9)), "room")
CORRIDOR = World((wall(-40.0, 1.2, 40.0, 1.2), wall(-40.0, -1.2, 40.0, -1.2)), "corridor")


def _mapped(world: World, path: np.ndarray, scan_at: np.ndarray) -> tuple[RBPF, Beams]:
    """A one-particle filter whose map holds noiseless scans drawn at the poses of
    ``path``, and the beams of a scan at ``scan_at``."""
    slam = RBPF(CFG, seed=0, initial_pose=tuple(path[0]))
    for k, pose in enumerate(path):
        draw_scan(slam.maps, LaserScan(k, LIDAR.scan(world, pose, np.random.default_rng(k)),
                                       LIDAR.angles, pose), pose[None, :], CFG)
    ranges = LIDAR.scan(world, scan_at, np.random.default_rng(len(path)))
    return slam, Beams.from_scan(ranges, LIDAR.angles, CFG)


def _refine(slam: RBPF, beams: Beams, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pose, info = refine_lines(KernelField.of(slam.maps, CFG), start[None, :], beams, CFG)
    return pose[0], info[0]


def test_scan_normals_are_across_walls_even_at_their_ends_and_absent_for_isolated_returns(
) -> None:
    # A wall y = 2 seen from the origin, a corner onto the wall x = 1.5, a lone return
    # far behind it, and two more returns on x = 1.5.
    wall_pts = [[x, 2.0] for x in np.linspace(-1.0, 1.5, 6)]
    side_pts = [[1.5, y] for y in np.linspace(1.6, 0.4, 4)]
    hit = np.array(wall_pts + side_pts + [[6.0, 0.2], [1.5, 0.0], [1.5, -0.4]])
    normals = scan_normals(hit, 0.05)
    # Along each wall, its ends included: the first beam and the corner (which ends the
    # first wall) from the two on one side, the last before the lone return likewise.
    assert np.allclose(np.abs(normals[0:6]), [0.0, 1.0])
    assert np.allclose(np.abs(normals[6:10]), [1.0, 0.0])
    # The lone return and the two after it: no three of them on a line.
    assert np.all(normals[10:13] == 0.0)
    assert np.allclose(np.hypot(normals[:10, 0], normals[:10, 1]), 1.0)
    # Within the tolerance: a wall's returns 2 cm off its line still have its normal.
    noisy = np.array([[x, 2.0 + 0.02 * (-1) ** i] for i, x in enumerate(np.linspace(-1, 1, 9))])
    assert np.all(np.abs(scan_normals(noisy, 0.05)[1:-1, 1]) > 0.99)
    assert np.all(scan_normals(noisy, 0.01) == 0.0)


def _tilt_rms_deg(normals: np.ndarray) -> float:
    """RMS angle (degrees) of normals from the y axis (those of a wall y = const)."""
    tilt = np.degrees(np.arctan2(normals[:, 0], np.abs(normals[:, 1])))
    return float(np.sqrt(np.mean(tilt ** 2)))


def test_a_wider_span_tilts_the_normals_of_a_noisy_wall_less() -> None:
    """Range noise tilts a normal by about the noise over the line's length: across
    ends k beams either side, k times less than across the two neighbours."""
    rng = np.random.default_rng(3)
    x = np.linspace(-3.0, 3.0, 121)  # 5 cm apart
    hit = np.stack([x, 2.0 + rng.normal(0.0, 0.01, len(x))], axis=1)
    inner = slice(4, -4)  # beams that every span up to 4 can centre on
    tilt = {k: _tilt_rms_deg(scan_normals(hit, 0.05, k)[inner]) for k in (1, 2, 3, 4)}
    assert tilt[1] / tilt[2] > 1.6 and tilt[1] / tilt[3] > 2.4 and tilt[2] / tilt[4] > 1.6
    # Every inner beam of the wall has a unit normal whatever the span.
    for k in (1, 2, 4):
        assert np.allclose(np.hypot(*scan_normals(hit, 0.05, k)[inner].T), 1.0)


def test_a_wider_span_falls_back_to_shorter_lines_at_corners_and_lone_returns() -> None:
    """Where the long line does not fit (a corner within the span, a lone return), the
    normal is the shorter span's: the same normals as span 1 on the corner scene, and
    none for the isolated returns; a span longer than the scan is no error."""
    wall_pts = [[x, 2.0] for x in np.linspace(-1.0, 1.5, 6)]
    side_pts = [[1.5, y] for y in np.linspace(1.6, 0.4, 4)]
    hit = np.array(wall_pts + side_pts + [[6.0, 0.2], [1.5, 0.0], [1.5, -0.4]])
    narrow = scan_normals(hit, 0.05, 1)
    for k in (2, 3, 50):
        wide = scan_normals(hit, 0.05, k)
        assert np.allclose(np.abs(wide), np.abs(narrow))
        assert np.all(wide[10:13] == 0.0)
    three = np.array([[0.0, 2.0], [0.1, 2.0], [0.2, 2.0]])
    assert np.allclose(np.abs(scan_normals(three, 0.05, 5)), [0.0, 1.0])


def test_the_normal_span_must_be_a_positive_whole_number() -> None:
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match="line_normal_span"):
            SlamConfig(line_normal_span=bad)


def test_recovers_a_known_offset_in_a_room() -> None:
    """A pose 4 cm and 3 cm off and turned 0.6 degrees, in a map drawn at the truth,
    comes back to within 5 mm and 0.1 degrees (the climb's grid ends within a cell)."""
    truth = np.array([-0.5, -0.3, 0.4])
    slam, beams = _mapped(ROOM, truth[None, :], truth)
    pose, info = _refine(slam, beams, truth + np.array([0.04, -0.03, np.radians(0.6)]))
    assert np.hypot(*(pose[:2] - truth[:2])) < 0.005
    assert abs(np.degrees(pose[2] - truth[2])) < 0.1
    assert np.all(np.linalg.eigvalsh(info) > 0)


def test_a_corridor_pins_the_pose_across_it_and_leaves_it_free_along_it() -> None:
    """In a corridor longer than the scanner's range the side walls say nothing about
    the position along it: a start 3 cm along stays there, and the information along is
    a thousandth of that across; 3 cm to the side comes back to within 5 mm."""
    truth = np.array([0.0, 0.0, 0.0])
    path = np.array([[x, 0.0, 0.0] for x in np.arange(-4.0, 4.01, 0.1)])
    slam, beams = _mapped(CORRIDOR, path, truth)
    along, info = _refine(slam, beams, truth + np.array([0.03, 0.0, 0.0]))
    assert abs(along[0] - 0.03) < 0.005
    assert info[0, 0] < 1e-3 * info[1, 1]
    aside, _ = _refine(slam, beams, truth + np.array([0.0, 0.03, 0.0]))
    assert abs(aside[1]) < 0.005


def test_fusion_takes_the_prior_where_the_scan_says_nothing_and_the_scan_where_it_is_sure(
) -> None:
    matched = np.array([[1.0, 2.0, np.pi / 2]])  # heading +y: forward is +y
    predicted = np.array([[1.3, 2.4, np.pi / 2]])
    std = np.array([[0.1, 0.1]])
    sure_across = np.diag([1e8, 0.0, 1.0])[None]  # pins x (lateral), nothing on y
    fused = fuse_information(matched, sure_across, predicted, std)[0]
    assert abs(fused[0] - 1.0) < 1e-4 and abs(fused[1] - 2.4) < 1e-9
    assert fused[2] == matched[0, 2]
    # Equal information on both sides: halfway along each axis.
    equal = np.diag([100.0, 100.0, 1.0])[None]
    assert np.allclose(fuse_information(matched, equal, predicted, std)[0, :2], [1.15, 2.2])
    # The prior's deviations are along the pose's axes: a tight forward (y) prior.
    tight_forward = np.array([[0.001, 1e3]])
    fused = fuse_information(matched, equal, predicted, tight_forward)[0]
    assert abs(fused[1] - 2.4) < 1e-3 and abs(fused[0] - 1.0) < 1e-3


def test_a_pinned_match_does_not_trail_a_drifting_odometry() -> None:
    """A short drive in a room with a box in it, the odometry drifting 1 cm, 0.5 cm and
    0.11 degrees a step: the pose stays within 1 cm of the truth (the information from
    the likelihood's lsigma instead of the residuals let it trail the odometry, 5.4 cm
    off after nine steps; without the refinement 2.7 cm). Two runs of the same seed give
    the same digest."""
    path = np.array([[-1.5 + 0.25 * k, -1.0 + 0.1 * k, 0.3] for k in range(9)])
    digests, errors = [], []
    for _ in range(2):
        slam = RBPF(SlamConfig(particles=5, line_refine=True, linear_update=0.2), seed=3,
                    initial_pose=tuple(path[0]))
        last = None
        for k, pose in enumerate(path):
            odom = pose + np.array([0.01 * k, -0.005 * k, 0.002 * k])
            for out in slam.step(LaserScan(k, LIDAR.scan(ROOM, pose, np.random.default_rng(k)),
                                           LIDAR.angles, odom)):
                if isinstance(out, PoseEstimate):
                    last = out.pose
        assert last is not None
        digests.append(slam.digest())
        errors.append(np.hypot(*(np.asarray(last)[:2] - path[-1, :2])))
    assert digests[0] == digests[1]
    assert max(errors) < 0.01

