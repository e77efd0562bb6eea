"""Per-cell mean hit position, matching between full updates, the trajectory tree."""

from __future__ import annotations

import numpy as np
import pytest

from agents.grid.geometry import GridGeometry
from agents.robot import metrics
from agents.robot.config import SlamConfig
from agents.robot.events import LaserScan, PoseEstimate
from agents.robot.particle_maps import ParticleMaps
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
    beams = Beams(np.array([[1.0, 0.0]]))
    at_mean, ll_mean = field.evaluate(np.array([0]), np.array([[[1.09, 1.51, 0.0]]]), beams,
                                      with_likelihood=True)
    at_centre, _ = field.evaluate(np.array([0]), np.array([[[1.05, 1.55, 0.0]]]), beams)
    assert at_mean[0, 0] == pytest.approx(1.0, abs=1e-3)
    assert ll_mean is not None and ll_mean[0, 0] == pytest.approx(0.0, abs=1e-2)
    d2 = 0.04**2 + 0.04**2
    assert at_centre[0, 0] == pytest.approx(np.exp(-d2 / cfg.sigma), abs=1e-3)


def _between(step_true: np.ndarray, step_odom: np.ndarray, climb_free_test: bool = True
             ) -> tuple[PoseEstimate, np.ndarray, np.ndarray]:
    world = arena().world
    lidar = Lidar(max_range=10.1, range_noise_std=0.0)
    pose = np.array([4.0, 2.5, 0.3])
    slam = RBPF(SlamConfig(particles=4, climb_free_test=climb_free_test), seed=0,
                initial_pose=tuple(pose))
    slam.step(LaserScan(0, lidar.scan(world, pose, np.random.default_rng(0)), lidar.angles,
                        pose))
    moved, odom = pose + step_true, pose + step_odom
    out = slam.step(LaserScan(1, lidar.scan(world, moved, np.random.default_rng(1)),
                              lidar.angles, odom))
    est = out[0]
    assert isinstance(est, PoseEstimate) and not est.updated  # below linear/angular update
    assert np.array_equal(slam.trajectory()[-1], est.pose)
    return est, moved, odom


@pytest.mark.parametrize(("climb_free_test", "floor"), [(True, 8), (False, 10)])
def test_a_scan_far_from_the_previous_one_is_scan_matched_between_updates(
        climb_free_test: bool, floor: int) -> None:
    # 0.67 m since the previous scan (> half of linear_update): odometry up to 6 cm and
    # 0.03 rad off (12 seeded draws) is corrected by matching the best particle; a hill
    # climb may stop on a local maximum, so most (not all) draws must get there (8 of
    # the 12 with the free-cell test in the climb, 11 without).
    rng = np.random.default_rng(0)
    recovered = 0
    for _ in range(12):
        step = np.array([0.6, 0.3, 0.05])
        est, moved, _ = _between(step, step + rng.uniform(-1, 1, 3) * [0.06, 0.06, 0.03],
                                 climb_free_test)
        recovered += bool(np.hypot(*(est.pose[:2] - moved[:2])) < 0.03
                          and abs(est.pose[2] - moved[2]) < 0.015)
    assert recovered >= floor


def test_a_scan_close_to_the_previous_one_follows_odometry_between_updates() -> None:
    est, _, odom = _between(np.array([0.3, 0.1, 0.05]), np.array([0.2, 0.15, 0.0]))
    assert np.allclose(est.pose, odom)  # GMapping: the last full update moved by odometry


def test_trajectory_is_each_particles_own_history_through_resampling() -> None:
    run = simulate(arena(), "C", seed=0, max_scans=120)
    # Resampling at any unevenness of the weights: the bookkeeping is what is tested.
    slam = RBPF(SlamConfig(particles=8, resample_threshold=0.99), seed=1,
                initial_pose=tuple(run.ground_truth[0]))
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


LAYERS = ("data", "field", "mean", "hits")


def _copy_of(maps: ParticleMaps, particle: int) -> ParticleMaps:
    """A one-particle map holding exactly ``particle``'s layers, sharing nothing."""
    g = maps.geometry
    single = ParticleMaps(1, g, occ_threshold=maps.occ_threshold / 100)
    rows, cols = np.divmod(np.arange(g.rows * g.cols), g.cols)
    for name in LAYERS:
        single.set_layer(name, 0, rows, cols, maps.layer(name, particle).reshape(-1))
    return single


def _mapped(particles: int, scans: int = 40) -> RBPF:
    run = simulate(arena(), "C", seed=0, max_scans=scans)
    slam = RBPF(SlamConfig(particles=particles), seed=2, initial_pose=tuple(run.ground_truth[0]))
    for scan in run.scans:
        slam.step(scan)
    return slam


def test_resampling_shares_tiles_and_gives_whole_equal_maps() -> None:
    slam = _mapped(6)
    maps = slam.maps
    before = {name: [maps.layer(name, i) for i in range(6)] for name in LAYERS}
    in_use = maps.tiles_in_use
    idx = np.array([4, 4, 4, 1, 0, 1])
    assert maps.resample(idx) == 3
    for name, old in before.items():
        for i in range(6):
            assert np.array_equal(maps.layer(name, i), old[idx[i]]), (name, i)
    # Copies hold the very same tiles (no cell was copied); dead particles' tiles are free.
    written = int(np.count_nonzero(maps.table[4]))
    assert maps.shared_tiles(0, 1) == maps.shared_tiles(0, 2) == written > 0
    assert maps.tiles_in_use < in_use


def test_copy_on_write_never_lets_one_particles_write_into_anothers_map() -> None:
    slam = _mapped(5)
    maps = slam.maps
    idx = np.array([2, 2, 2, 0, 2])
    maps.resample(idx)
    # References: independent one-particle copies of each particle's map.
    refs = [_copy_of(maps, i) for i in range(5)]
    # Each particle integrates a different scan (different sensor cells and beams).
    rng = np.random.default_rng(5)
    g = maps.geometry
    start = np.stack([np.full(5, g.cols // 2), np.full(5, g.rows // 2)], axis=1)
    start += rng.integers(-20, 20, (5, 2))
    end = start[:, None, :] + rng.integers(-60, 60, (5, 30, 2))
    end = np.clip(end, 0, [g.cols - 1, g.rows - 1])
    hit = rng.random((5, 30)) < 0.8
    maps.integrate(start, end, hit, 0.85, -0.4, -4.0, 4.0)
    for i, ref in enumerate(refs):
        ref.integrate(start[i:i + 1], end[i:i + 1], hit[i:i + 1], 0.85, -0.4, -4.0, 4.0)
        for name in LAYERS:
            assert np.array_equal(maps.layer(name, i), ref.layer(name, 0)), (name, i)
    # The writes un-shared only the tiles they touched: copies still share the rest.
    assert 0 < maps.shared_tiles(0, 1) < int(np.count_nonzero(maps.table[0]))
    assert int(maps.refcount[1:maps.capacity][maps.refcount[1:maps.capacity] > 0].sum()) == \
        int(np.count_nonzero(maps.table))


def test_a_write_into_a_shared_tile_leaves_the_other_holders_unchanged() -> None:
    maps = ParticleMaps(3, GridGeometry(0.0, 0.0, 1.0, 70, 70))
    rows, cols = np.divmod(np.arange(70 * 70), 70)
    maps.set_layer("data", 0, rows, cols, np.full(len(rows), 5, dtype=np.int16))
    maps.resample(np.array([0, 0, 0]))
    copied = maps.tiles_copied
    maps.set_layer("data", 1, np.array([3]), np.array([66]), np.array([-9], dtype=np.int16))
    assert maps.tiles_copied == copied + 1  # one tile, not the whole map
    assert int(maps.layer("data", 1)[3, 66]) == -9
    for i in (0, 2):
        assert int(maps.layer("data", i)[3, 66]) == 5
    assert np.count_nonzero(maps.layer("data", 1) != maps.layer("data", 0)) == 1


def _field_from_scratch(maps: ParticleMaps, particle: int) -> np.ndarray:
    occ = maps.layer("data", particle) > maps.occ_threshold
    rows, cols = occ.shape
    code = np.zeros(occ.shape, dtype=np.uint8)
    for (dr, dc), value in zip(maps.offset_lut[1:], range(1, len(maps.offset_lut)),
                               strict=True):
        shifted = np.zeros_like(occ)  # shifted[r, c] = occ[r + dr, c + dc] (inside)
        shifted[max(-dr, 0):rows - max(dr, 0), max(-dc, 0):cols - max(dc, 0)] = \
            occ[max(dr, 0):rows + min(dr, 0) or None, max(dc, 0):cols + min(dc, 0) or None]
        code = np.where(shifted, np.maximum(code, value), code).astype(np.uint8)
    return code


def test_incremental_kernel_field_equals_the_field_computed_from_scratch() -> None:
    slam = _mapped(4, scans=80)
    for i in range(4):
        assert np.array_equal(slam.maps.layer("field", i), _field_from_scratch(slam.maps, i)), i


def test_kernel_field_stays_exact_through_resampling_growth_and_border_hits() -> None:
    """Random scans (ending anywhere, the grid border included), resampling, growth."""
    rng = np.random.default_rng(11)
    for kernel, shift in ((1, 3), (2, 4), (1, 5)):
        maps = ParticleMaps(5, GridGeometry.covering(-2, -2, 2, 2, 0.1), kernel, tile_shift=shift)
        for _ in range(15):
            if rng.random() < 0.3:
                maps.resample(np.sort(rng.integers(0, 5, 5)))
            if rng.random() < 0.2:
                x, y = rng.uniform(-6, 6, 2)
                maps.ensure_contains(x, y, x + 0.5, y + 0.5, margin=float(rng.uniform(0, 1)))
            g = maps.geometry
            start = np.stack([rng.integers(0, g.cols, 5), rng.integers(0, g.rows, 5)], axis=1)
            end = np.stack([rng.integers(0, g.cols, (5, 25)), rng.integers(0, g.rows, (5, 25))],
                           axis=2)
            maps.integrate(start, end, rng.random((5, 25)) < 0.7, 0.85, -0.4, -4.0, 4.0)
        for i in range(5):
            assert np.array_equal(maps.layer("field", i), _field_from_scratch(maps, i)), (kernel, i)
        # Reference counts: every table entry but the empty tile counts once.
        live = maps.refcount[1:maps.capacity]
        assert int(live[live > 0].sum()) == int(np.count_nonzero(maps.table))
