"""``climb_beam_spacing``: the climbs score one beam per that many degrees of a fine
scanner (off by default), the weight, the refinement and the search every beam."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from agents.robot.config import SlamConfig
from agents.robot.scan_matcher import Beams, KernelField, climb_stride, likelihood, optimize
from agents.sim.lidar import Lidar
from agents.sim.scenarios import arena

from .test_match_kernel import _maps


@pytest.mark.parametrize(("beams", "fov_deg", "lskip", "spacing", "stride"), [
    (180, 180, 0, 1.0, 1),    # SICK at 1 degree: every beam, as before
    (181, 180, 0, 1.0, 1),
    (361, 180, 0, 1.0, 2),    # 0.5 degrees: every second
    (360, 180, 0, 1.0, 2),
    (1081, 270, 0, 1.0, 4),   # a 0.25-degree scanner
    (361, 180, 1, 1.0, 1),    # lskip has already left one in two
    (361, 180, 0, 0.0, 1),    # 0: every beam
    (361, 180, 0, 2.0, 4),
])
def test_the_climbs_take_one_beam_per_spacing(beams: int, fov_deg: float, lskip: int,
                                              spacing: float, stride: int) -> None:
    angles = Lidar(beams=beams, fov=math.radians(fov_deg)).angles
    assert climb_stride(angles, lskip + 1, spacing) == stride


def test_the_subset_is_fixed_by_the_scan_order_not_by_which_beams_returned() -> None:
    cfg = SlamConfig(max_urange=8.0, climb_beam_spacing=1.0)
    angles = Lidar(beams=361).angles
    ranges = np.full(361, 5.0)
    ranges[[3, 4, 10]] = 0.0      # no return
    ranges[20] = 9.0              # beyond the usable range
    beams = Beams.from_scan(ranges, angles, cfg)
    kept = np.flatnonzero((ranges > 0) & (ranges < cfg.max_urange))
    assert len(beams.hit_xy) == len(kept)  # the weight and the refinement see them all
    assert beams.climb_rows is not None
    assert np.array_equal(kept[beams.climb_rows], [i for i in kept if i % 2 == 0])
    climbing = beams.for_climb()
    assert np.array_equal(climbing.hit_xy, beams.hit_xy[beams.climb_rows])
    assert climbing.free_xy is not None and beams.free_xy is not None
    assert np.array_equal(climbing.free_xy, beams.free_xy[beams.climb_rows])
    assert Beams.from_scan(ranges, angles, SlamConfig(max_urange=8.0)).climb_rows is None
    # With lskip the stride counts the beams it kept: 1081 beams at 0.25 degrees, one in
    # two kept, the climbs take one in four of the scan's.
    wide = Lidar(beams=1081, fov=math.radians(270)).angles
    skipped = Beams.from_scan(np.full(1081, 5.0), wide, cfg.replace(lskip=1))
    assert len(skipped.hit_xy) == 541 and skipped.climb_rows is not None
    assert np.array_equal(np.flatnonzero(np.arange(1081) % 2 == 0)[skipped.climb_rows],
                          np.flatnonzero(np.arange(1081) % 4 == 0))
    # None of the subset's beams returned: the climbs take every beam, not none.
    odd = np.where(np.arange(361) % 2 == 1, 5.0, 0.0)
    only_odd = Beams.from_scan(odd, angles, cfg)
    assert len(only_odd.hit_xy) == 180 and only_odd.climb_rows is None
    coarse = Beams.from_scan(np.full(180, 5.0), Lidar(beams=180).angles, cfg)
    assert coarse.climb_rows is None and coarse.for_climb() is coarse


def test_a_climb_scores_only_its_beams_and_the_weight_all() -> None:
    maps, cfg, pose, _ = _maps(False)
    cfg = cfg.replace(climb_beam_spacing=1.0)
    lidar = Lidar(beams=361, max_range=10.1, range_noise_std=0.01)
    ranges = lidar.scan(arena().world, pose, np.random.default_rng(3))
    beams = Beams.from_scan(ranges, lidar.angles, cfg)
    assert beams.climb_rows is not None and len(beams.climb_rows) < len(beams.hit_xy)
    field = KernelField.of(maps, cfg)
    starts = pose + np.random.default_rng(4).normal(0, [0.05, 0.05, 0.02], (6, 3))
    owners = np.arange(6) % 3
    got, got_score = optimize(field, starts, beams, cfg, owners)
    subset = Beams(beams.hit_xy[beams.climb_rows], None if beams.free_xy is None
                   else beams.free_xy[beams.climb_rows])
    want, want_score = optimize(field, starts, subset, cfg, owners)
    assert np.array_equal(got, want) and np.array_equal(got_score, want_score)
    every, _ = optimize(field, starts, Beams(beams.hit_xy, beams.free_xy), cfg, owners)
    assert not np.array_equal(every, got)  # the beams left out would have moved them
    # The weight is the likelihood of every beam, not of the climbs' subset.
    weight = likelihood(field, got[:3], beams)
    assert all(np.array_equal(a, b) for a, b in zip(
        weight, likelihood(field, got[:3], Beams(beams.hit_xy, beams.free_xy)), strict=True))
    assert not np.array_equal(weight[1], likelihood(field, got[:3], subset)[1])


@pytest.mark.parametrize(("flag", "field"), [("--climb-beam-spacing", "climb_beam_spacing"),
                                            ("--graze-margin", "graze_margin")])
def test_the_command_line_sets_the_option_and_the_figures_say_it(tmp_path: Path, flag: str,
                                                                  field: str) -> None:
    from typer.testing import CliRunner

    from coordinator.cli.app import app

    for args, want in (([], 0.0), ([flag, "1"], 1.0)):
        out = tmp_path / f"f{want}.json"
        res = CliRunner().invoke(app, ["slam", "run", "--scenario", "arena", "--particles",
                                       "2", "--max-scans", "3", "--json", str(out), *args])
        assert res.exit_code == 0, res.output
        assert json.loads(out.read_text())[field] == want
    res = CliRunner().invoke(app, ["slam", "run", "--scenario", "arena", flag, "-1"])
    assert res.exit_code == 2
