"""Degenerate matches (``SlamConfig.degenerate_ratio``): along the direction a scan
hardly constrains (a corridor's length) the fusion takes the motion prior, not the
climbs' result."""

from __future__ import annotations

import numpy as np

from agents.robot.config import SlamConfig
from agents.robot.events import LaserScan
from agents.robot.rbpf import RBPF
from agents.robot.scan_matcher import drop_degenerate, fuse_information
from agents.sim.lidar import Lidar
from agents.sim.world import World, wall

# A corridor far longer than the scanner's range: its side walls pin the robot across,
# nothing pins it along.
CORRIDOR = World((wall(-40.0, 1.2, 40.0, 1.2), wall(-40.0, -1.2, 40.0, -1.2)), "corridor")
LIDAR = Lidar(max_range=10.1, range_noise_std=0.01)


def test_the_weak_direction_loses_its_information_below_the_ratio_only() -> None:
    # Heading +x; the scan pins y (1e6) and claims 2e4 along x, a ratio of 0.02.
    info = np.diag([2e4, 1e6, 1.0])[None]
    assert np.allclose(drop_degenerate(info, 0.05)[0], np.diag([0.0, 1e6]))
    assert np.allclose(drop_degenerate(info, 0.01)[0], np.diag([2e4, 1e6]))
    # The direction is the eigenvector's, not an axis: the same scan turned by 30 deg.
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    dropped = drop_degenerate(turn @ info @ turn.T, 0.05)[0]
    along, across = turn[:2, 0], turn[:2, 1]
    assert abs(along @ dropped @ along) < 1e-6 and np.isclose(across @ dropped @ across, 1e6)


def test_along_a_degenerate_match_the_fusion_keeps_the_prior() -> None:
    """The climbs ended 5 cm behind the prior along the corridor and on it across; the
    scan's claimed information along it (2e4 per m^2, 7 mm) outweighs the prior's
    (0.1 m): without the ratio the fused pose keeps the climbs' 5 cm."""
    matched = np.array([[-0.05, 0.0, 0.0]])
    predicted = np.array([[0.0, 0.02, 0.0]])
    std = np.array([[0.1, 0.1]])
    info = np.diag([2e4, 1e6, 1.0])[None]
    trusted = fuse_information(matched, info, predicted, std)[0]
    assert trusted[0] < -0.049
    fused = fuse_information(matched, info, predicted, std, degenerate_ratio=0.05)[0]
    assert abs(fused[0]) < 1e-9 and abs(fused[1]) < 1e-4


def _along_error(degenerate_ratio: float) -> float:
    """The filter driven 12 m along the corridor with perfect odometry, a scan every
    0.25 m: the final along-track error of its trajectory (m)."""
    cfg = SlamConfig(particles=5, max_range=10.0, max_urange=10.0, linear_update=0.5,
                     degenerate_ratio=degenerate_ratio, weak_search=False)
    slam = RBPF(cfg, seed=1, initial_pose=(0.0, 0.0, 0.0))
    rng = np.random.default_rng(0)
    xs = np.arange(0.0, 12.01, 0.25)
    for k, x in enumerate(xs):
        pose = np.array([x, 0.0, 0.0])
        slam.step(LaserScan(k, LIDAR.scan(CORRIDOR, pose, rng), LIDAR.angles, pose))
    return float(slam.trajectory()[-1, 0] - xs[-1])


def test_a_long_corridor_no_longer_drifts_along_itself() -> None:
    """With the climbs' result trusted along the corridor the trajectory drifts more
    than 0.2 m in 12 m although the odometry is perfect; with the weak direction left to
    the motion prior it stays within 2 cm."""
    assert abs(_along_error(0.0)) > 0.2
    assert abs(_along_error(0.05)) < 0.02
