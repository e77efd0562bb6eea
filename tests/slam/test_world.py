"""The simulated world: what each sensor can see, scenarios, determinism."""

from __future__ import annotations

import numpy as np

from agents.sim.lidar import Lidar
from agents.sim.scenarios import arena, loop, simulate
from agents.sim.world import World, box, wall


def _world() -> World:
    return World((
        box(2.0, -0.5, 2.4, 0.5, z_max=0.1, name="low"),
        box(3.0, -0.5, 3.4, 0.5, z_min=1.0, z_max=1.2, name="high"),
        wall(4.0, -1.0, 4.0, 1.0, material="glass", texture=0.0),
        wall(5.0, -1.0, 5.0, 1.0),
    ))


def test_lidar_plane_misses_low_high_and_glass() -> None:
    w = _world()
    r = w.raycast(np.zeros(2), np.array([0.0]), 10.0, z=0.3)
    assert abs(r[0] - 4.95) < 1e-9  # the opaque wall's near face
    plan = w.raycast(np.zeros(2), np.array([0.0]), 10.0, z=None, see_glass=True)
    assert abs(plan[0] - 2.0) < 1e-9


def test_3d_raycast_sees_every_height_but_not_glass() -> None:
    w = _world()
    eye = np.array([0.0, 0.0, 0.3])
    to_low = np.array([[2.2, 0.0, 0.05 - 0.3]])  # aimed at the low box
    assert np.isfinite(w.raycast_3d(eye, to_low, 10.0)[0])
    to_high = np.array([[3.0, 0.0, 1.1 - 0.3]])
    d = w.raycast_3d(eye, to_high, 10.0)[0]
    assert abs(d - np.linalg.norm(to_high)) < 1e-6
    level = np.array([[1.0, 0.0, 0.0]])  # between the boxes' heights, glass ignored
    assert abs(w.raycast_3d(eye, level, 10.0)[0] - 4.95) < 1e-9
    top = w.raycast_3d(np.array([2.2, 0.0, 1.0]), np.array([[0.0, 0.0, -1.0]]), 5.0)[0]
    assert abs(top - 0.9) < 1e-9  # looking down onto the low box's top


def test_lidar_max_range_returns_and_noise() -> None:
    w = _world()
    lidar = Lidar(beams=180, max_range=6.1, range_noise_std=0.01)
    pose = np.array([0.0, 0.0, np.pi])  # facing away: nothing within range behind
    r = lidar.scan(w, pose, np.random.default_rng(0))
    assert r.shape == (180,) and np.all(r == 6.1)
    r2 = lidar.scan(w, np.zeros(3), np.random.default_rng(0))
    mid = r2[90]
    assert 4.9 < mid < 5.0 and mid != 4.95


def test_scenarios_match_the_paper() -> None:
    a = arena()
    names = {o.name for o in a.world.obstacles}
    assert {"1-low-box", "2-table-top", "3-shelf", "4-low-platform", "5-hanging-panel"} <= names
    glass = [o for o in a.world.obstacles if o.material == "glass"]
    assert len(glass) == 2
    for o in a.world.obstacles:
        if o.name[:1].isdigit():
            assert o.z_max < 0.3 or o.z_min > 0.3  # outside the LiDAR plane
    loop_sc = loop()
    length = np.sum(np.hypot(*np.diff(loop_sc.path, axis=0).T))
    assert 165 <= length <= 185


def test_simulation_is_seeded_and_deterministic() -> None:
    a = simulate(arena(), "A", seed=4, max_scans=40)
    b = simulate(arena(), "A", seed=4, max_scans=40)
    c = simulate(arena(), "A", seed=5, max_scans=40)
    assert np.array_equal(a.ground_truth, b.ground_truth)
    assert all(np.array_equal(x.ranges, y.ranges) and np.array_equal(x.odom, y.odom)
               for x, y in zip(a.scans, b.scans, strict=True))
    assert not np.array_equal(a.odometry_at_scans, c.odometry_at_scans)
    assert max(s.ranges.max() for s in a.scans) <= 6.1
