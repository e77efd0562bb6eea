"""Motion model, N_eff, ray casting and grid bookkeeping on hand-made cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.grid.geometry import FREE, OCCUPIED, UNKNOWN, GridGeometry
from agents.grid.rays import trace_rays
from agents.robot.config import SlamConfig
from agents.robot.motion_model import compose, draw_from_motion, relative_motion
from agents.robot.particle_maps import ParticleMaps, _border_band
from agents.robot.rbpf import n_eff


def _spread(step: tuple[float, float, float]) -> np.ndarray:
    rng = np.random.default_rng(1)
    poses = np.zeros((4000, 3))
    out = draw_from_motion(poses, np.zeros(3), np.array(step), 0.1, 0.2, 0.1, 0.2, rng)
    return np.asarray(out.std(axis=0))


def test_motion_model_spread_grows_with_motion() -> None:
    small, large = _spread((0.1, 0.0, 0.0)), _spread((1.0, 0.0, 0.0))
    assert np.all(large > 5 * small)
    turn_small, turn_large = _spread((0.0, 0.0, 0.1)), _spread((0.0, 0.0, 1.0))
    assert turn_large[2] > 5 * turn_small[2]


def test_motion_model_zero_motion_has_no_spread_and_mean_follows_odometry() -> None:
    assert np.all(_spread((0.0, 0.0, 0.0)) == 0)
    rng = np.random.default_rng(2)
    start = np.array([1.0, 2.0, np.pi / 2])
    out = draw_from_motion(np.repeat(start[None], 4000, 0), np.zeros(3), np.array([1.0, 0, 0]),
                           0.1, 0.2, 0.1, 0.2, rng)
    assert np.allclose(out[:, :2].mean(axis=0), [1.0, 3.0], atol=0.02)


def test_compose_and_relative_motion_are_inverse() -> None:
    a = np.array([1.0, -2.0, 0.7])
    b = np.array([-0.5, 3.0, -2.9])
    assert np.allclose(compose(a, relative_motion(a, b)), b)


def test_n_eff_uniform_is_n_and_single_is_one() -> None:
    assert n_eff(np.full(30, 1 / 30)) == pytest.approx(30.0)
    w = np.zeros(30)
    w[7] = 1.0
    assert n_eff(w) == pytest.approx(1.0)
    assert 1.0 < n_eff(np.array([0.7, 0.2, 0.1])) < 3.0
    with pytest.raises(ValueError):
        n_eff(np.zeros(3))


def test_trace_rays_hand_made_cells() -> None:
    start = np.array([[0, 0], [0, 0], [2, 2], [0, 0]])
    end = np.array([[4, 0], [0, -3], [5, 5], [4, 2]])
    cols, rows, ray = trace_rays(start, end)
    cells = {k: list(zip(cols[ray == k].tolist(), rows[ray == k].tolist(), strict=True))
             for k in range(4)}
    assert cells[0] == [(0, 0), (1, 0), (2, 0), (3, 0)]
    assert cells[1] == [(0, 0), (0, -1), (0, -2)]
    assert cells[2] == [(2, 2), (3, 3), (4, 4)]
    # slope 1/2: rows floor(t/2 + 1/2) = 0, 1, 1, 2 (half rounds up)
    assert cells[3] == [(0, 0), (1, 1), (2, 1), (3, 2)]


def test_integrate_marks_free_and_hit_cells_exactly() -> None:
    g = GridGeometry(0.0, 0.0, 1.0, 5, 6)
    maps = ParticleMaps(1, g)
    start = np.array([[0, 2]])
    end = np.array([[[5, 2], [0, 4]]])
    hit = np.array([[True, False]])  # second beam is a max-range beam: clears only
    maps.integrate(start, end, hit, 0.85, -0.4, -4.0, 4.0)
    occ = maps.occupancy(0)
    expected = np.full((5, 6), UNKNOWN, dtype=np.int8)
    expected[2, 0:5] = FREE
    expected[2, 5] = OCCUPIED
    expected[3, 0] = FREE
    expected[4, 0] = FREE
    assert np.array_equal(occ, expected)
    # Log-odds: once per scan, even though both beams start in cell (0, 2).
    assert maps.logodds(0)[2, 0] == pytest.approx(-0.4)
    assert maps.logodds(0)[2, 5] == pytest.approx(0.85)
    # The kernel field knows the occupied cell and its neighbours.
    field = maps.layer("field", 0)
    assert field[2, 5] == maps.occupied_code
    assert field[1, 4] > 0 and field[0, 3] == 0


def _fill(maps: ParticleMaps, particle: int, value: int) -> None:
    g = maps.geometry
    rows, cols = np.divmod(np.arange(g.rows * g.cols), g.cols)
    maps.set_layer("data", particle, rows, cols, np.full(len(rows), value, dtype=np.int16))


def test_resample_shares_tiles_and_copies_nothing() -> None:
    g = GridGeometry(0.0, 0.0, 1.0, 2, 2)
    maps = ParticleMaps(4, g)
    for i in range(4):
        _fill(maps, i, i)
    in_use = maps.tiles_in_use
    duplicated = maps.resample(np.array([1, 1, 1, 3]))
    assert duplicated == 2
    assert [int(maps.layer("data", i)[0, 0]) for i in range(4)] == [1, 1, 1, 3]
    # The three copies of particle 1 hold the very same tiles; particles 0 and 2's old
    # tiles went back to the pool.
    assert maps.shared_tiles(0, 1) == maps.shared_tiles(1, 2) > 0
    assert maps.shared_tiles(0, 3) == 0
    assert maps.tiles_in_use == in_use // 2


def test_grid_grows_in_the_tile_table_and_keeps_contents() -> None:
    maps = ParticleMaps(2, GridGeometry.covering(-1, -1, 1, 1, 0.5))
    for i in range(2):
        _fill(maps, i, 7)
    x0, y0 = maps.geometry.x0, maps.geometry.y0
    pool = maps.capacity
    assert maps.ensure_contains(-30.0, -1.0, 1.0, 40.0, margin=0.0)
    dc, dr = maps.geometry.offset_of(GridGeometry(x0, y0, 0.5, 1, 1))
    g = maps.geometry
    for i in range(2):
        data = maps.layer("data", i)
        assert data.shape == (g.rows, g.cols)
        assert np.all(data[dr:dr + 5, dc:dc + 5] == 7)
        assert np.count_nonzero(data) == 25  # the new area is unknown space
    assert maps.geometry.contains(-30.0, -1.0, 1.0, 40.0)
    assert maps.capacity == pool  # growing the grid allocated no cells




def test_config_defaults_are_gmapping_and_validated() -> None:
    c = SlamConfig()
    assert (c.particles, c.linear_update, c.angular_update, c.resample_threshold) == (
        30, 1.0, 0.5, 0.5)
    assert (c.sigma, c.kernel_size, c.lstep, c.astep, c.iterations, c.lsigma, c.ogain) == (
        0.05, 1, 0.05, 0.05, 5, 0.075, 3.0)
    assert (c.srr, c.srt, c.str, c.stt, c.delta) == (0.1, 0.2, 0.1, 0.2, 0.05)
    with pytest.raises(ValueError):
        SlamConfig(particles=0)
    with pytest.raises(ValueError):
        SlamConfig(resample_threshold=1.5)
    with pytest.raises(ValueError):
        SlamConfig(occ_threshold=-0.1)


@pytest.mark.parametrize("threshold", [0.0, 0.3])
def test_occupancy_of_tiled_maps_matches_the_log_odds(threshold: float) -> None:
    maps = ParticleMaps(2, GridGeometry(0.0, 0.0, 0.05, 70, 90), occ_threshold=threshold)
    rows, cols = np.divmod(np.arange(70 * 90), 90)
    raw = np.random.default_rng(0).integers(-400, 400, len(rows)).astype(np.int16)
    maps.set_layer("data", 1, rows, cols, raw)
    for particle in (0, 1):
        data = maps.layer("data", particle)
        expected = np.full(data.shape, UNKNOWN, dtype=np.int8)
        expected[data < 0] = FREE
        expected[data > maps.occ_threshold] = OCCUPIED
        assert np.array_equal(maps.occupancy(particle), expected)
    assert np.array_equal(maps.layer("data", 1).reshape(-1), raw)


@settings(max_examples=200, deadline=None)
@given(st.integers(-6, 6), st.integers(-6, 6), st.integers(1, 14), st.integers(1, 14),
       st.integers(1, 8))
def test_border_band_is_the_cells_within_k_of_the_edge(r0: int, c0: int, rows: int,
                                                       cols: int, k: int) -> None:
    br, bc = _border_band(r0, c0, rows, cols, k)
    got = list(zip(br.tolist(), bc.tolist(), strict=True))
    assert len(got) == len(set(got))  # each cell once
    want = {(r, c) for r in range(r0, r0 + rows) for c in range(c0, c0 + cols)
            if min(r - r0, r0 + rows - 1 - r, c - c0, c0 + cols - 1 - c) < k}
    assert set(got) == want
