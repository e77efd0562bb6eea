"""The compiled scan score and climb against the definition, and across thread counts.

The oracle here reads each particle's map as dense arrays (occupancy and mean hit
position per cell) and scores a pose beam by beam as the scan matcher's docstring
defines it, with none of the kernel field, the tiles or the index arithmetic the
compiled code uses.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.grid.geometry import GridGeometry
from agents.grid.rays import trace_rays
from agents.robot.config import SlamConfig
from agents.robot.kernel_threads import THREADS_ENV
from agents.robot.map_kernel import touch_tiles, traced_cells
from agents.robot.particle_maps import MIN_RAYS_PER_THREAD, ParticleMaps
from agents.robot.rbpf import RBPF
from agents.robot.scan_matcher import NULL_LIKELIHOOD, Beams, KernelField, optimize
from agents.sim.lidar import Lidar
from agents.sim.scenarios import arena, simulate

LIDAR = Lidar(beams=90, max_range=10.1, range_noise_std=0.01)


def _maps(symmetric: bool) -> tuple[ParticleMaps, SlamConfig, np.ndarray, Beams]:
    """Three particles' maps of the arena, each drawn from slightly different poses,
    and a scan to match against them."""
    cfg = SlamConfig(particles=3)
    world = arena().world
    rng = np.random.default_rng(7)
    truth = np.array([4.0, 2.5, 0.3])
    maps = ParticleMaps(3, GridGeometry.covering(-2, -2, 16, 10, cfg.delta),
                        neighbour_mask=symmetric)
    for k in range(6):
        at = truth + np.array([0.3 * k, 0.1 * k, 0.05 * k])
        ranges = LIDAR.scan(world, at, rng)
        use = ranges < LIDAR.max_range
        r, a = ranges[use], LIDAR.angles[use]
        poses = at[None, :] + rng.normal(0, [0.03, 0.03, 0.01], (3, 3))
        ang = poses[:, 2:3] + a[None, :]
        ends = np.stack([poses[:, 0:1] + r * np.cos(ang), poses[:, 1:2] + r * np.sin(ang)], -1)
        g = maps.geometry
        maps.integrate(g.to_cells(poses[:, :2]), g.to_cells(ends),
                       np.ones(ends.shape[:2], dtype=bool), cfg.l_occ, cfg.l_free, cfg.l_min,
                       cfg.l_max, ends)
    ranges = LIDAR.scan(world, truth + np.array([0.8, 0.3, 0.1]), rng)
    return maps, cfg, truth + np.array([0.8, 0.3, 0.1]), Beams.from_scan(ranges, LIDAR.angles,
                                                                         cfg)


def _oracle(maps: ParticleMaps, cfg: SlamConfig, particle: int, pose: np.ndarray,
            beams: Beams, free_test: str) -> tuple[float, float]:
    """Score and log-likelihood of one pose by the definition (dense arrays, loops)."""
    g = maps.geometry
    occ = maps.layer("data", particle) > maps.occ_threshold
    mx, my = maps.mean_hit(particle)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    offsets = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]

    def cell(x: float, y: float) -> tuple[int, int]:
        return math.floor((y - g.y0) / g.delta), math.floor((x - g.x0) / g.delta)

    def occupied(r: int, co: int) -> bool:
        return 0 <= r < g.rows and 0 <= co < g.cols and bool(occ[r, co])

    score = ll = 0.0
    assert beams.free_xy is not None
    for (hx, hy), (fx, fy) in zip(beams.hit_xy, beams.free_xy, strict=True):
        ex, ey = pose[0] + c * hx - s * hy, pose[1] + s * hx + c * hy
        r, co = cell(ex, ey)
        fr, fc = cell(pose[0] + c * fx - s * fy, pose[1] + s * fx + c * fy)
        # Kernel cells occupied around the end point (the symmetric test: and not
        # around the free point at the same offset); the nearest, ties to the larger
        # (row, col) offset, as the field's codes order them.
        near = [o for o in offsets if occupied(r + o[0], co + o[1])
                and not (free_test == "symmetric" and occupied(fr + o[0], fc + o[1]))]
        free_blocked = free_test in ("score", "likelihood") and occupied(fr, fc)
        if free_test == "score" and free_blocked:
            near = []
        if not near:
            ll += NULL_LIKELIHOOD / cfg.lsigma
            continue
        dr, dc = min(near, key=lambda o: (o[0] ** 2 + o[1] ** 2, -o[0], -o[1]))
        d2 = (ex - mx[r + dr, co + dc]) ** 2 + (ey - my[r + dr, co + dc]) ** 2
        score += math.exp(-d2 / cfg.sigma)
        ll += (NULL_LIKELIHOOD if free_blocked else -d2) / cfg.lsigma
    return score, ll


@pytest.mark.parametrize("free_test", ["score", "likelihood", "none", "symmetric"])
def test_the_compiled_score_is_the_definition(free_test: str) -> None:
    maps, cfg, pose, beams = _maps(free_test == "symmetric")
    field = KernelField.of(maps, cfg)  # the free-cell test in score and likelihood
    if free_test == "likelihood":
        field = field.without_free_test()  # in the likelihood only
    elif free_test == "symmetric":
        field = field.with_symmetric_test()
    elif free_test == "none":
        # Beams without free points: no test at all (the motion-prior fusion's reading).
        beams_scored = Beams(beams.hit_xy)
    rng = np.random.default_rng(3)
    poses = pose + rng.normal(0, [0.05, 0.05, 0.02], (3, 4, 3))
    score, ll = field.evaluate(np.arange(3), poses,
                               beams_scored if free_test == "none" else beams,
                               with_likelihood=True)
    found = 0
    for p in range(3):
        for k in range(4):
            want_s, want_ll = _oracle(maps, cfg, p, poses[p, k], beams, free_test)
            assert score[p, k] == pytest.approx(want_s, rel=1e-9, abs=1e-9)
            assert ll is not None and ll[p, k] == pytest.approx(want_ll, rel=1e-9, abs=1e-9)
            found += want_s > 0
    assert found == 12  # the poses overlap the maps: the test compares real scores


def test_the_climb_ends_on_a_local_maximum_and_threads_do_not_change_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    maps, cfg, pose, beams = _maps(False)
    field = KernelField.of(maps, cfg)
    rng = np.random.default_rng(5)
    starts = pose + rng.normal(0, [0.08, 0.08, 0.04], (24, 3))
    owners = np.arange(24) % 3
    monkeypatch.setenv(THREADS_ENV, "1")
    one, one_score = optimize(field, starts, beams, cfg, owners)
    monkeypatch.setenv(THREADS_ENV, "3")
    three, three_score = optimize(field, starts, beams, cfg, owners)
    assert np.array_equal(one, three) and np.array_equal(one_score, three_score)
    start_score, _ = field.evaluate(owners, starts[:, None, :], beams)
    assert np.all(one_score >= start_score[:, 0])
    assert np.mean(one_score > start_score[:, 0]) > 0.5  # most starts did climb
    # No move of the last step size scores higher (GMapping's stopping rule).
    step = 0.5 ** cfg.iterations
    moves = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    around = one[:, None, :] + moves[None] * np.array([cfg.lstep, cfg.lstep, cfg.astep]) * step
    near, _ = field.evaluate(owners, around, beams)
    assert np.all(near <= one_score[:, None] + 1e-9)
    at, _ = field.evaluate(owners, one[:, None, :], beams)
    assert at[:, 0] == pytest.approx(one_score, abs=1e-9)


def test_a_run_is_the_same_on_one_thread_and_on_several(
        monkeypatch: pytest.MonkeyPatch) -> None:
    run = simulate(arena(), "C", 0, max_scans=60)

    def digest() -> str:
        x, y, th = (float(v) for v in run.ground_truth[0])
        slam = RBPF(SlamConfig(particles=12), seed=0, initial_pose=(x, y, th))
        for scan in run.scans:
            slam.step(scan)
        assert slam.updates > 3
        return slam.digest()

    monkeypatch.setenv(THREADS_ENV, "1")
    single = digest()
    monkeypatch.setenv(THREADS_ENV, "2")
    assert digest() == single


def _reference_trace(start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cell t of a ray of n = max(|dx|, |dy|) steps: floor(start + 1/2 + t d / n)."""
    cols, rows = [], []
    for (c0, r0), (c1, r1) in zip(start, end, strict=True):
        n = max(abs(c1 - c0), abs(r1 - r0))
        for t in range(n):
            cols.append(math.floor(c0 + 0.5 + t * ((c1 - c0) / n)))
            rows.append(math.floor(r0 + 0.5 + t * ((r1 - r0) / n)))
    return np.array(cols, dtype=np.int64), np.array(rows, dtype=np.int64)


def test_trace_rays_is_the_dda_of_the_definition() -> None:
    rng = np.random.default_rng(11)
    start = rng.integers(-40, 40, (300, 2))
    end = start + rng.integers(-90, 90, (300, 2))
    end[:5] = start[:5]  # zero-length rays traverse nothing
    cols, rows, ray = trace_rays(start, end)
    want_c, want_r = _reference_trace(start, end)
    assert np.array_equal(cols, want_c) and np.array_equal(rows, want_r)
    lengths = np.maximum(np.abs(end - start)[:, 0], np.abs(end - start)[:, 1])
    assert np.array_equal(ray, np.repeat(np.arange(300), lengths))


def test_a_scan_changes_each_cell_once_and_a_hit_wins() -> None:
    maps = ParticleMaps(1, GridGeometry(0.0, 0.0, 1.0, 20, 20))
    # Three beams from (0, 0): two along row 0 to (9, 0) and (6, 0), one ending on (4, 0).
    start = np.array([[0, 0]])
    end = np.array([[[9, 0], [6, 0], [4, 0]]])
    maps.integrate(start, end, np.array([[False, False, True]]), 0.85, -0.4, -4.0, 4.0)
    data = maps.layer("data", 0)
    assert data[0, 2] == -40  # traversed by all three beams: one free update
    assert data[0, 4] == 85  # traversed by two, hit by one: the hit, on the old value
    assert data[0, 8] == -40 and data[0, 9] == -40  # a max-range end clears
    assert data[0, 10] == 0 and data[1, 2] == 0


def test_a_climb_with_fixed_beams_scores_only_the_beams_found_at_its_start() -> None:
    maps, cfg, pose, beams = _maps(False)
    field = KernelField.of(maps, cfg).without_free_test()
    rng = np.random.default_rng(8)
    for particle in range(3):
        start = pose + rng.normal(0, [0.04, 0.04, 0.02])
        single = [Beams(beams.hit_xy[b:b + 1]) for b in range(len(beams.hit_xy))]
        found = np.array([field.evaluate(np.array([particle]), start[None, None, :], one)[0][0, 0]
                          > 0 for one in single])
        assert 0 < found.sum() < len(found)  # some beams find nothing there
        fixed, fixed_score = optimize(field, start[None, :], beams, cfg,
                                      np.array([particle]), fixed_beams=True)
        subset, subset_score = optimize(field, start[None, :], Beams(beams.hit_xy[found]), cfg,
                                        np.array([particle]))
        assert np.array_equal(fixed, subset) and np.array_equal(fixed_score, subset_score)
        every, _ = optimize(field, start[None, :], beams, cfg, np.array([particle]))
        assert not np.array_equal(every, fixed)  # the beams left out did change the climb


def test_the_map_update_walks_the_cells_of_trace_rays_in_each_particles_tiles() -> None:
    maps = ParticleMaps(3, GridGeometry(0.0, 0.0, 0.05, 300, 300))
    rng = np.random.default_rng(12)
    start = rng.integers(100, 200, (3, 2))
    end = start[:, None, :] + rng.integers(-90, 90, (3, 40, 2))
    maps.resample(np.array([0, 0, 1]))  # particles 0 and 1 share tiles until written
    starts, ends = np.repeat(start, 40, axis=0), end.reshape(-1, 2)
    labels = np.repeat(np.arange(3), 40)
    geo = np.array([maps.row_off, maps.col_off, maps.tile_shift, maps.tile_rows,
                    maps.tile_cols], dtype=np.int64)
    touched = np.zeros(maps.table.size, dtype=bool)
    touch_tiles(starts, ends, labels, geo, touched)
    cols, rows, ray = trace_rays(starts, ends, labels)
    r_all = np.concatenate([rows, ends[:, 1]]) + maps.row_off
    c_all = np.concatenate([cols, ends[:, 0]]) + maps.col_off
    keys = maps._tile_keys(np.concatenate([ray, labels]), r_all, c_all)
    assert np.array_equal(np.flatnonzero(touched), np.unique(keys))
    part, trow, tcol, index = traced_cells(starts, ends, labels, geo, maps.table.reshape(-1))
    assert np.array_equal(part, ray) and np.array_equal(trow, rows + maps.row_off)
    assert np.array_equal(tcol, cols + maps.col_off)
    tiles = maps.table.reshape(-1)[maps._tile_keys(ray, trow, tcol)]
    assert np.array_equal(index, maps._pool_index(tiles.astype(np.int64), trow, tcol))


def test_the_map_update_is_the_same_on_one_thread_and_on_several(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Particles share out among threads (``MIN_RAYS_PER_THREAD``): every layer of every
    particle, the tile tables and the copies made must not depend on how many, also
    where particles that share tiles fall on either side of a thread's run and where
    cells stop being occupied (their kernel field is recomputed)."""
    n, b = 11, 300  # 3300 rays: runs of particles [0, 3), [3, 7), [7, 11) on three threads
    assert n * b // MIN_RAYS_PER_THREAD >= 3
    rng = np.random.default_rng(21)
    start = rng.integers(150, 250, (n, 2))
    scans = [start[:, None, :] + rng.integers(-120, 120, (n, b, 2)) for _ in range(4)]
    hits = [rng.random((n, b)) < 0.8 for _ in range(4)]
    lost = []

    def build(threads: str) -> ParticleMaps:
        monkeypatch.setenv(THREADS_ENV, threads)
        maps = ParticleMaps(n, GridGeometry(0.0, 0.0, 0.05, 400, 400))
        for k, (end, hit) in enumerate(zip(scans, hits, strict=True)):
            before = maps.layer("data", 4) > maps.occ_threshold
            # l_free outweighs l_occ: a cell hit once and then crossed is free again.
            maps.integrate(start, end, hit, 0.85, -0.9, -4.0, 4.0)
            lost.append(int((before & ~(maps.layer("data", 4) > maps.occ_threshold)).sum()))
            if k == 0:  # shared tiles across the runs' edges, until written
                maps.resample(np.array([2, 2, 2, 2, 6, 6, 6, 6, 6, 9, 9]))
        return maps

    one, three = build("1"), build("3")
    assert sum(lost) > 0  # cells did stop being occupied
    for p in range(n):
        for layer in ("data", "field", "mean", "hits"):
            assert np.array_equal(one.layer(layer, p), three.layer(layer, p)), (p, layer)
    assert np.array_equal(one.table, three.table)
    assert one.tiles_copied == three.tiles_copied > 0
