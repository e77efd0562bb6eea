"""Options that change the free-cell test: the symmetric (per-offset) test and the
two-stage climb (on by default since it halved the error on the shared office log),
measured here against the single-stage filter of earlier rounds."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents.robot.config import SlamConfig
from agents.robot.rbpf import RBPF, draw_scan
from agents.robot.scan_matcher import _BIT_LENGTH, Beams, KernelField, optimize
from agents.sim.scenarios import arena, simulate


def _run(cfg: SlamConfig, n_scans: int = 80) -> RBPF:
    run = simulate(arena(), "C", seed=0, max_scans=n_scans)
    slam = RBPF(cfg, seed=3, initial_pose=tuple(run.ground_truth[0]))
    for scan in run.scans:
        slam.step(scan)
    return slam


def test_kernel_mask_agrees_with_the_kernel_field() -> None:
    """The nearest occupied kernel cell named by the mask is the field's, in every
    particle's map (gains and losses of occupancy both kept up to date)."""
    slam = _run(SlamConfig(particles=6, symmetric_free_test=True))
    assert slam.updates > 5
    for i in range(slam.maps.n):
        mask = slam.maps.layer("nmask", i).astype(np.int64)
        assert np.array_equal(np.take(_BIT_LENGTH, mask), slam.maps.layer("field", i))
        assert np.count_nonzero(mask) > 100


def test_symmetric_free_test_needs_the_small_kernel() -> None:
    with pytest.raises(ValueError):
        SlamConfig(kernel_size=2, symmetric_free_test=True)


def test_symmetric_free_test_pulls_the_climb_back_less() -> None:
    """In a map built from the true poses, the climb from the true pose moves back by
    2.4 cm per scan with the one-point test in the score and by under 1 cm with the
    per-offset test (arena, 0.75 m spacing)."""
    run = simulate(arena(), "C", seed=0).subsampled(0.75)
    along: dict[bool, list[float]] = {}
    for symmetric in (False, True):
        cfg = SlamConfig(particles=1, symmetric_free_test=symmetric)
        slam = RBPF(cfg, seed=0, initial_pose=tuple(run.ground_truth[0]))
        along[symmetric] = []
        for k, (scan, truth) in enumerate(zip(run.scans, run.ground_truth, strict=True)):
            if k:
                beams = Beams.from_scan(scan.ranges, scan.angles, cfg)
                found, _ = optimize(KernelField.of(slam.maps, cfg), truth[None, :], beams, cfg)
                d = found[0, :2] - truth[:2]
                along[symmetric].append(d[0] * np.cos(truth[2]) + d[1] * np.sin(truth[2]))
            draw_scan(slam.maps, scan, truth[None, :], slam.config)
    assert float(np.mean(along[False])) < -0.015
    assert abs(float(np.mean(along[True]))) < 0.012


@pytest.mark.parametrize("options", [
    {"unbiased_refine": True},
    {"unbiased_refine": True, "refine_scale": 0.25},
    {"unbiased_refine": True, "refine_scale": 0.25, "refine_symmetric": True},
])
def test_two_stage_climb_moves_the_poses_and_keeps_the_estimate(options: dict[str, Any]
                                                                ) -> None:
    """The two-stage climb gives other poses than the single-stage filter on the same
    run, about as close to the truth (arena, 8 particles, 80 scans)."""
    run = simulate(arena(), "C", seed=0, max_scans=80)
    ends = {}
    single = SlamConfig(particles=8, unbiased_refine=False, refine_scale=1.0)
    for name, cfg in (("base", single),
                      ("two", single.replace(**options))):
        slam = RBPF(cfg, seed=3, initial_pose=tuple(run.ground_truth[0]))
        for scan in run.scans:
            slam.step(scan)
        ends[name] = (slam.updates, slam.poses[slam.best].copy())
    assert ends["two"][0] == ends["base"][0] > 3
    assert not np.array_equal(ends["base"][1], ends["two"][1])
    truth = run.ground_truth[-1]
    err = {k: float(np.hypot(*(v[1][:2] - truth[:2]))) for k, v in ends.items()}
    assert err["two"] < max(2 * err["base"], 0.15), err


def test_refine_scale_is_a_power_of_one_half() -> None:
    SlamConfig(refine_scale=0.125)
    for bad in (0.3, 0.0, 2.0):
        with pytest.raises(ValueError):
            SlamConfig(refine_scale=bad)


def test_the_pose_climb_from_the_start_is_not_held_back_by_the_free_cell_test() -> None:
    """In a map built from the true poses of a long-range loop (180 beams, 80 m, 1.5 cm
    noise, a scan a metre), the filter's match from 5 cm before and after the true
    pose: with the second climb from the first climb's end it ends 2.5 cm behind on
    average (the free-cell test pulled the first climb back, and the second finds a
    score flat within a cell); from where the first started, about 1 cm (0.95)."""
    from agents.robot.scan_matcher import match
    from agents.sim.lidar import Lidar
    from agents.sim.scenarios import scenario

    lidar = Lidar(beams=180, max_range=80.0, range_noise_std=0.015, no_return=81.91)
    run = simulate(scenario("loop"), "C", 0, lidar=lidar).subsampled(1.0)
    along: dict[bool, float] = {}
    for from_start in (False, True):
        cfg = SlamConfig(particles=1, refine_from_start=from_start)
        slam = RBPF(cfg, seed=0, initial_pose=tuple(run.ground_truth[0]))
        ends: list[float] = []
        for k, (scan, truth) in enumerate(zip(run.scans, run.ground_truth, strict=True)):
            if k:
                beams = Beams.from_scan(scan.ranges, scan.angles, cfg)
                heading = np.array([np.cos(truth[2]), np.sin(truth[2])])
                starts = np.array([[*(truth[:2] + o * heading), truth[2]] for o in (-0.05, 0.05)])
                found, _, _ = match(KernelField.of(slam.maps, cfg), starts, beams, cfg,
                                    particles=np.zeros(2, dtype=np.int64))
                ends.extend((found[:, :2] - truth[:2]) @ heading)
            draw_scan(slam.maps, scan, truth[None, :], cfg)
        along[from_start] = float(np.mean(ends))
    assert along[False] < -0.02, along
    assert -0.013 < along[True] < 0.005, along
