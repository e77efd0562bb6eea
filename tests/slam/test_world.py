"""The simulated world: what each sensor can see, scenarios, determinism."""

from __future__ import annotations

import numpy as np

from agents.sim.lidar import Lidar
from agents.sim.scenarios import (
    arena,
    corridors,
    loop,
    offices,
    scenario,
    shared_geometry,
    simulate,
)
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


def test_the_long_corridors_are_long_bare_and_closed() -> None:
    """The corridor world: about 250 m of driving, and along its path the scan sees the
    side walls a metre either side, and ahead along most of a leg nothing but them."""
    sc = corridors()
    length = np.sum(np.hypot(*np.diff(sc.path, axis=0).T))
    assert 240 <= length <= 260
    lidar = Lidar(beams=3, fov=np.pi, max_range=80.0, range_noise_std=0.0)
    # Half way along the first leg, between the corner and the junction at x = 28:
    # the side walls are 1 m away (to the wall's face, 5 cm thick), the far wall of the
    # leg, 50 m ahead.
    ranges = lidar.scan(sc.world, np.array([14.0, 0.0, 0.0]), np.random.default_rng(0))
    assert np.allclose(ranges[[0, 2]], 0.95, atol=1e-6)
    assert 50.0 < ranges[1] < 51.0


def test_the_clockwise_corridors_are_the_same_building_driven_the_other_way() -> None:
    """``corridors-cw``: the same walls, the same length of driving, every corner a right
    turn instead of a left one."""
    ccw, cw = corridors(), scenario("corridors-cw")
    assert cw.world.obstacles == ccw.world.obstacles
    assert cw.name == "corridors-cw"
    assert shared_geometry("corridors-cw") == shared_geometry("corridors")
    for sc, sign in ((ccw, 1.0), (cw, -1.0)):
        legs = np.diff(sc.path, axis=0)
        assert 240 <= np.sum(np.hypot(*legs.T)) <= 260
        turns = legs[:-1, 0] * legs[1:, 1] - legs[:-1, 1] * legs[1:, 0]
        # Every corner, the start's at the end too, is turned the same way.
        assert np.all(np.sign(turns) == sign)


def test_the_office_floor_has_rooms_either_side_and_a_path_through_their_doors() -> None:
    """``offices``: a corridor loop with 4 x 4 m rooms both sides; the path keeps half a
    door's width from every wall, so it goes through doors and nowhere through a wall,
    and it enters one room per leg."""
    from scipy import ndimage

    sc = offices()
    length = np.sum(np.hypot(*np.diff(sc.path, axis=0).T))
    assert 140 <= length <= 165
    grid, g = sc.world.truth_grid(0.05)
    clearance = ndimage.distance_transform_edt(~grid) * g.delta
    pts = np.concatenate([np.linspace(a, b, int(np.hypot(*(b - a)) / 0.05) + 2)
                          for a, b in zip(sc.path[:-1], sc.path[1:], strict=True)])
    cols = np.round((pts[:, 0] - g.x0) / g.delta).astype(int)
    rows = np.round((pts[:, 1] - g.y0) / g.delta).astype(int)
    assert clearance[rows, cols].min() >= 0.45
    # The rooms' middles, 3 m from the corridor's centre line: one per leg.
    off_line = np.minimum.reduce([np.abs(sc.path[:, 1]), np.abs(sc.path[:, 1] - 24.0),
                                  np.abs(sc.path[:, 0]), np.abs(sc.path[:, 0] - 36.0)])
    assert int(np.sum(np.isclose(off_line, 3.0))) == 4
    # Every room has its door: from the corridor the scan sees into rooms either side.
    lidar = Lidar(beams=181, fov=np.pi, max_range=80.0, range_noise_std=0.0)
    # Along the first leg, a beam more than 60 degrees to the side meets a corridor wall
    # within 1.16 m unless it goes through a door: on each side some places see through
    # one, and most do not.
    rng = np.random.default_rng(0)
    through = np.array([[np.any(lidar.scan(sc.world, np.array([x, 0.0, 0.0]), rng)[side] > 2.0)
                         for side in (lidar.angles > np.radians(60),
                                      lidar.angles < -np.radians(60))]
                        for x in np.arange(6.0, 31.0, 1.0)])
    assert np.all(through.sum(axis=0) >= 4)
    assert np.all(through.sum(axis=0) <= 0.75 * len(through))
    assert scenario("offices").world.obstacles == sc.world.obstacles
    assert shared_geometry("offices").cols * 0.05 >= 36.0 + 2 * 6.0


def test_simulation_is_seeded_and_deterministic() -> None:
    a = simulate(arena(), "A", seed=4, max_scans=40)
    b = simulate(arena(), "A", seed=4, max_scans=40)
    c = simulate(arena(), "A", seed=5, max_scans=40)
    assert np.array_equal(a.ground_truth, b.ground_truth)
    assert all(np.array_equal(x.ranges, y.ranges) and np.array_equal(x.odom, y.odom)
               for x, y in zip(a.scans, b.scans, strict=True))
    assert not np.array_equal(a.odometry_at_scans, c.odometry_at_scans)
    assert max(s.ranges.max() for s in a.scans) <= 6.1


def test_lidar_beam_geometry_and_no_return_value_as_in_carmen_logs() -> None:
    from agents.sim.carmen import beam_angles

    for n in (180, 181, 360, 361):
        assert np.allclose(Lidar(beams=n).angles, beam_angles(n))
    world = arena().world
    pose = np.array([5.0, 4.0, 0.0])
    far = Lidar(beams=361, max_range=3.0, range_noise_std=0.0, no_return=81.91)
    r = far.scan(world, pose, np.random.default_rng(0))
    assert np.any(r == 81.91) and np.all((r <= 3.0) | (r == 81.91))


def test_subsampled_run_keeps_one_scan_per_spacing() -> None:
    run = simulate(loop(), "C", seed=0, max_scans=400)
    thin = run.subsampled(1.0)
    gt = thin.ground_truth
    assert np.array_equal(gt[0], run.ground_truth[0]) and len(thin.scans) == len(gt)
    steps = np.hypot(*np.diff(gt[:, :2], axis=0).T)
    turns = np.abs(np.angle(np.exp(1j * np.diff(gt[:, 2]))))
    assert np.all((steps >= 1.0 - 1e-9) | (turns >= 0.5 - 1e-9))
    assert np.all(steps < 1.2)
    assert 0.25 * len(run.scans) / 10 < len(thin.scans) < len(run.scans) / 5
