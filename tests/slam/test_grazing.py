"""``graze_margin``: a beam that meets its wall at a grazing angle stops clearing free
space before it runs through the wall's own cells (off by default, measured in
docs/results/slam-grazing.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.grid.geometry import GridGeometry
from agents.robot.config import SlamConfig
from agents.robot.events import LaserScan
from agents.robot.particle_maps import LAYERS, ParticleMaps
from agents.robot.rbpf import draw_scan
from agents.robot.scan_matcher import FREE_CELL_RATIO, Beams, graze_margins

WALL_Y = 1.0  # a straight wall along x, 1 m to the robot's left


def _wall_scan(angles: np.ndarray) -> np.ndarray:
    """Ranges from the origin, heading 0, to the wall y = WALL_Y (no noise)."""
    return np.asarray(WALL_Y / np.sin(angles), dtype=np.float64)


def test_the_margin_is_the_cotangent_of_the_grazing_angle_in_cells() -> None:
    cfg = SlamConfig(graze_margin=1.0)
    angles = np.radians(np.arange(10.0, 171.0, 1.0))
    r = _wall_scan(angles)
    got = graze_margins(r, angles, cfg)
    # the wall is along x: a beam at angle a meets it at grazing angle a (or 180 - a)
    want = cfg.delta / np.abs(np.tan(angles))
    assert np.all(want < r)  # no margin here reaches the beam's start
    assert np.allclose(got, want, atol=1e-9)
    assert got[angles == math.radians(90)] == pytest.approx(0.0, abs=1e-9)  # head on
    assert got.max() == pytest.approx(cfg.delta / math.tan(math.radians(10)))
    # twice the margin, twice as far back
    assert np.allclose(graze_margins(r, angles, cfg.replace(graze_margin=2)), 2 * want,
                       atol=1e-9)


def test_an_isolated_return_clears_to_its_end() -> None:
    cfg = SlamConfig(graze_margin=1.0)
    angles = np.radians(np.arange(20.0, 41.0, 1.0))
    r = _wall_scan(angles)
    r[10] = 1.5  # a return off the wall: no line fits through it
    got = graze_margins(r, angles, cfg)
    assert got[10] == 0.0
    assert np.all(got[[0, 1, 2, 6, 14, 20]] > 0)


def test_the_margin_never_passes_the_sensor() -> None:
    """A wall 3 cm away: along it the margin would reach past the beam's start; it
    stops there, and the map update clears nothing behind the robot."""
    cfg = SlamConfig(graze_margin=1.0)
    angles = np.radians(np.arange(2.0, 179.0, 1.0))
    r = np.asarray(0.03 / np.sin(angles), dtype=np.float64)
    got = graze_margins(r, angles, cfg)
    capped = cfg.delta / np.abs(np.tan(angles)) >= r
    assert capped.sum() > 10
    assert np.allclose(got[capped], r[capped]) and np.all(got <= r)
    maps = _draw(cfg, [(np.array([1.0, 0.0, 0.0]), r, angles)])
    g = maps.geometry
    x_of_col = g.x0 + (np.arange(maps.logodds(0).shape[1]) + 0.5) * g.delta
    behind = maps.logodds(0)[:, x_of_col < 1.0 - 2 * g.delta]
    assert not np.any(behind < 0), "nothing cleared behind the sensor"


def test_a_max_range_beam_still_clears_to_its_end() -> None:
    """Its far part, past the wall the others end on, is cleared as without the margin."""
    angles = np.radians(np.arange(20.0, 41.0, 1.0))
    r = _wall_scan(angles)
    r[10] = 6.0  # longer than max_urange: it clears up to 4 m and marks nothing

    def far_part(cfg: SlamConfig) -> np.ndarray:
        maps = _draw(cfg.replace(max_urange=4.0, max_range=10.0), [(np.zeros(3), r, angles)])
        g, lo = maps.geometry, maps.logodds(0)
        y_of_row = g.y0 + (np.arange(lo.shape[0]) + 0.5) * g.delta
        return np.asarray(lo[y_of_row > WALL_Y + 2 * g.delta] < 0)

    cleared = far_part(SlamConfig())
    assert cleared.sum() > 20
    assert np.array_equal(far_part(SlamConfig(graze_margin=1.0)), cleared)


def _draw(cfg: SlamConfig, scans: list[tuple[np.ndarray, np.ndarray, np.ndarray]]
          ) -> ParticleMaps:
    maps = ParticleMaps(1, GridGeometry.covering(-1, -1, 12, 3, cfg.delta))
    for k, (pose, ranges, angles) in enumerate(scans):
        draw_scan(maps, LaserScan(k, ranges, angles, pose), pose[None, :], cfg)
    return maps


def test_a_grazing_beam_no_longer_clears_the_wall_it_runs_along() -> None:
    """First the wall is seen head on from x = 8 (its cells there marked occupied), then
    from x = 0 along it: the shallow beams' rays cross those cells on their way to the
    wall further on. With the margin the wall keeps its cells."""
    head_on = np.radians(np.linspace(60, 120, 61))
    along = np.radians(np.linspace(4, 30, 27))
    scans = [(np.array([8.0, 0.0, 0.0]), _wall_scan(head_on), head_on),
             (np.array([0.0, 0.0, 0.0]), _wall_scan(along), along)]
    xs = np.arange(7.6, 8.4, SlamConfig().delta)

    def wall_cells(maps: ParticleMaps) -> np.ndarray:  # the wall's cells by x = 7.6-8.4 m
        cells = maps.geometry.to_cells(np.stack([xs, np.full_like(xs, WALL_Y)], axis=1))
        return maps.logodds(0)[cells[:, 1], cells[:, 0]]

    wall = wall_cells(_draw(SlamConfig(), scans[:1]))
    assert np.all(wall > 0), "the head-on scan marks the wall"
    cleared = wall_cells(_draw(SlamConfig(), scans))
    kept = wall_cells(_draw(SlamConfig(graze_margin=1.0), scans))
    assert np.count_nonzero(cleared < wall) > 0, "without the margin the rays clear it"
    assert np.all(kept >= wall), "with the margin they stop short of it"


def test_with_every_free_end_at_the_end_the_map_is_as_before() -> None:
    """``integrate(free_end=cell_end)`` takes the other path (end tiles made private
    on their own) and must write exactly what ``integrate`` without it writes."""
    cfg = SlamConfig(particles=4)
    rng = np.random.default_rng(5)
    geo = GridGeometry.covering(-6, -6, 6, 6, cfg.delta)
    a, b = ParticleMaps(4, geo), ParticleMaps(4, geo)
    for _ in range(3):
        poses = rng.normal(0, [0.5, 0.5, 1.0], (4, 3))
        angles = np.linspace(-math.pi / 2, math.pi / 2, 90)
        r = rng.uniform(0.5, 5.0, 90)
        ang = poses[:, 2:3] + angles[None, :]
        ends = np.stack([poses[:, 0:1] + r * np.cos(ang), poses[:, 1:2] + r * np.sin(ang)], -1)
        cells, hit = geo.to_cells(ends), rng.random((4, 90)) < 0.8
        start = geo.to_cells(poses[:, :2])
        a.integrate(start, cells, hit, cfg.l_occ, cfg.l_free, cfg.l_min, cfg.l_max, ends)
        b.integrate(start, cells, hit, cfg.l_occ, cfg.l_free, cfg.l_min, cfg.l_max, ends,
                    free_end=cells)
        a.resample(np.array([0, 0, 1, 2]))
        b.resample(np.array([0, 0, 1, 2]))
    for p in range(4):
        for name in LAYERS:
            assert np.array_equal(a.layer(name, p), b.layer(name, p)), name


def test_the_margin_must_not_be_negative() -> None:
    with pytest.raises(ValueError, match="graze_margin"):
        SlamConfig(graze_margin=-1.0)


def test_end_cells_past_the_free_end_are_written_copy_on_write() -> None:
    """Beams that clear nothing (free end at the sensor) still mark their ends: in the
    writing particle's own copy of a tile, not in the one it shares."""
    cfg = SlamConfig(particles=2)
    geo = GridGeometry.covering(-6, -6, 6, 6, cfg.delta)
    maps = ParticleMaps(2, geo)
    angles = np.linspace(-1.0, 1.0, 40)

    def scan(at: np.ndarray, r: float, free_at_start: bool) -> None:
        ang = at[:, 2:3] + angles[None, :]
        ends = np.stack([at[:, 0:1] + r * np.cos(ang), at[:, 1:2] + r * np.sin(ang)], -1)
        cells, start = geo.to_cells(ends), geo.to_cells(at[:, :2])
        free_end = np.repeat(start[:, None, :], len(angles), axis=1) if free_at_start else None
        maps.integrate(start, cells, np.ones((2, len(angles)), dtype=bool), cfg.l_occ,
                       cfg.l_free, cfg.l_min, cfg.l_max, ends, free_end=free_end)

    scan(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), 3.0, False)
    maps.resample(np.array([0, 0]))  # both share every tile
    shared = maps.logodds(1)
    # particle 0 marks ends 2 m out, particle 1 looks the other way
    scan(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi]]), 2.0, True)
    mine, theirs = maps.logodds(0), maps.logodds(1)
    ahead = (slice(None), slice(geo.cols // 2, None))  # x > 0: only particle 0's ends
    assert np.count_nonzero(mine[ahead] > shared[ahead]) > 0
    assert np.array_equal(theirs[ahead], shared[ahead])


def test_the_free_cell_test_looks_behind_the_margin() -> None:
    angles = np.radians(np.arange(10.0, 171.0, 1.0))
    r = _wall_scan(angles)
    cfg = SlamConfig(graze_margin=1.0)
    margin = graze_margins(r, angles, cfg)
    for c, back in ((SlamConfig(), np.zeros(len(r))), (cfg, margin)):
        beams = Beams.from_scan(r, angles, c)
        assert beams.free_xy is not None
        free_r = np.hypot(beams.free_xy[:, 0], beams.free_xy[:, 1])
        assert np.allclose(free_r, np.maximum(r - c.delta * FREE_CELL_RATIO - back, 0))
        assert np.allclose(beams.hit_xy, np.stack([r * np.cos(angles), r * np.sin(angles)], 1))



@pytest.mark.parametrize("ranges", [
    [1.0],                         # one beam: no normal
    [1.0, 1.2],                    # two
    [np.nan, np.inf, 0.0, -1.0],   # nothing usable
    [90.0, 90.0, 90.0],            # every beam past max_urange: they only clear
])
def test_degenerate_scans_draw_with_the_margin_as_without(ranges: list[float]) -> None:
    r = np.asarray(ranges, dtype=np.float64)
    angles = np.linspace(-0.3, 0.3, len(r))
    on = _draw(SlamConfig(graze_margin=1.0, max_urange=80.0, max_range=100.0),
               [(np.zeros(3), r, angles)])
    off = _draw(SlamConfig(max_urange=80.0, max_range=100.0), [(np.zeros(3), r, angles)])
    assert np.array_equal(on.logodds(0), off.logodds(0))
    assert Beams.from_scan(r, angles, SlamConfig(graze_margin=1.0)).hit_xy.shape[1] == 2
