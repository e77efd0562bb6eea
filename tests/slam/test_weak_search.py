"""The correlative search along the weak direction (``SlamConfig.weak_search``): along a
corridor the side walls say nothing and the motion prior decides; an end wall in view
pins the pose; a scan that pins both directions keeps the refinement's result."""

from __future__ import annotations

import numpy as np

from agents.robot.config import SlamConfig
from agents.robot.events import LaserScan
from agents.robot.rbpf import RBPF, draw_scan
from agents.robot.scan_matcher import (
    Beams,
    KernelField,
    fuse_information,
    refine_lines_spread,
    weak_search,
)
from agents.sim.lidar import Lidar
from agents.sim.world import World, wall

LIDAR = Lidar(max_range=10.1, range_noise_std=0.01)
CFG = SlamConfig(particles=1, max_range=10.0, max_urange=10.0, weak_search=True)
# Side walls only (far longer than the scanner's range), and the same with an end wall.
CORRIDOR = World((wall(-40.0, 1.2, 40.0, 1.2), wall(-40.0, -1.2, 40.0, -1.2)), "corridor")
DEAD_END = World((*CORRIDOR.obstacles, wall(6.0, -1.2, 6.0, 1.2)), "dead end")


def _search(world: World, start: np.ndarray, predicted: np.ndarray,
            ) -> tuple[np.ndarray, np.ndarray]:
    """A map of scans drawn at x = -3..0 (true poses, heading +x), the scan at x = 0.5
    refined from ``start`` and fused with a prior at ``predicted`` (0.1 m either axis):
    (the refinement's fusion, the weak search's)."""
    slam = RBPF(CFG, seed=0, initial_pose=(-3.0, 0.0, 0.0))
    rng = np.random.default_rng(0)
    for k, x in enumerate(np.arange(-3.0, 0.01, 0.5)):
        pose = np.array([x, 0.0, 0.0])
        draw_scan(slam.maps, LaserScan(k, LIDAR.scan(world, pose, rng), LIDAR.angles, pose),
                  pose[None, :], CFG)
    truth = np.array([0.5, 0.0, 0.0])
    beams = Beams.from_scan(LIDAR.scan(world, truth, rng), LIDAR.angles, CFG)
    field = KernelField.of(slam.maps, CFG)
    refined, info, variance = refine_lines_spread(field, start[None, :], beams, CFG)
    std = np.array([[0.1, 0.1]])
    return (fuse_information(refined, info, predicted[None, :], std)[0],
            weak_search(field, refined, info, variance, predicted[None, :], std, beams,
                        CFG)[0])


def test_without_an_end_wall_the_prior_decides_along_the_corridor() -> None:
    """The match starts 6 cm behind the truth, the prior 3 cm ahead of it: the
    refinement's fusion keeps most of the match's error along the corridor (its side
    walls' tilted normals claim millimetres there), the weak search takes the prior's
    position; across, both are on the truth."""
    trusted, searched = _search(CORRIDOR, np.array([0.44, 0.0, 0.0]),
                                np.array([0.53, 0.0, 0.0]))
    assert trusted[0] < 0.47
    assert abs(searched[0] - 0.53) < 0.002
    assert abs(trusted[1]) < 0.01 and abs(searched[1]) < 0.01


def test_an_end_wall_in_view_pins_the_pose_along_the_corridor() -> None:
    """An end wall 5.5 m ahead, the match 10 cm behind the truth (beyond the
    refinement's one-cell reach) and the prior 8 cm ahead of it: the refinement's fusion
    stays behind, the weak search finds the end wall, within a centimetre of the truth."""
    trusted, searched = _search(DEAD_END, np.array([0.40, 0.0, 0.0]),
                                np.array([0.58, 0.0, 0.0]))
    assert trusted[0] < 0.42
    assert abs(searched[0] - 0.5) < 0.01 and abs(searched[1]) < 0.01


def _along_error(cfg: SlamConfig, gain: float) -> float:
    """The filter driven 12 m along the corridor, its odometry ``gain`` too long, a scan
    every 0.25 m: the final along-track error of its trajectory (m)."""
    slam = RBPF(cfg, seed=1, initial_pose=(0.0, 0.0, 0.0))
    rng = np.random.default_rng(0)
    for k, x in enumerate(np.arange(0.0, 12.01, 0.25)):
        pose = np.array([x, 0.0, 0.0])
        slam.step(LaserScan(k, LIDAR.scan(CORRIDOR, pose, rng), LIDAR.angles,
                            pose * np.array([1.0 + gain, 1.0, 1.0])))
    return float(slam.trajectory()[-1, 0] - 12.0)


def test_a_long_corridor_does_not_drift_along_itself() -> None:
    """With perfect odometry the filter without the search drifts more than 0.2 m in
    12 m of bare corridor; with it (the default), it stays within 2 cm. With odometry 3 %
    too long it follows the odometry (nothing in view says otherwise): 0.36 m."""
    base = SlamConfig(particles=5, max_range=10.0, max_urange=10.0, linear_update=0.5,
                      weak_search=False)
    assert abs(_along_error(base, 0.0)) > 0.2
    searched = base.replace(weak_search=True)
    assert abs(_along_error(searched, 0.0)) < 0.02
    assert abs(_along_error(searched, 0.03) - 0.36) < 0.05
