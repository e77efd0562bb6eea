"""``metrics.straight_legs`` and ``metrics.leg_headings``: the legs of a true path and
the heading error each leg and each turn took on."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from agents.robot import metrics


def _square(leg_scans: int = 20) -> np.ndarray:
    """A true path of four legs, each ``leg_scans`` scans one metre apart, joined by
    left turns of 90 degrees taken in three steps of 30."""
    poses, x, y, th = [], 0.0, 0.0, 0.0
    for _ in range(4):
        for _ in range(leg_scans):
            poses.append((x, y, th))
            x, y = x + math.cos(th), y + math.sin(th)
        for _ in range(3):
            th += math.radians(30.0)
            poses.append((x, y, th))
    return np.array(poses)


def test_the_legs_are_the_runs_between_turns() -> None:
    gt = _square()
    legs = metrics.straight_legs(gt)
    assert len(legs) == 4
    # The first leg: scans 0-19 (scan 20 has turned 30 degrees); each later leg starts
    # at the last of its turn's three scans, which has the leg's heading.
    assert legs[0] == (0, 19)
    for (_, b), (c, _) in itertools.pairwise(legs):
        assert c == b + 3
    for a, b in legs:
        assert np.ptp(gt[a:b + 1, 2]) == pytest.approx(0.0)
    # The first leg has 20 scans, the others 21: a leg as long as min_scans counts.
    assert len(metrics.straight_legs(gt, min_scans=20)) == 4
    assert metrics.straight_legs(gt, min_scans=21) == legs[1:]
    assert metrics.straight_legs(gt, min_scans=22) == []
    # A leg that runs to the path's last scan ends there.
    assert metrics.straight_legs(gt[:-3])[-1] == (legs[-1][0], len(gt) - 4)
    # A path with no steps, or only turns, has none.
    assert metrics.straight_legs(gt[:1]) == []
    assert metrics.straight_legs(gt[19:23]) == []


def test_a_leg_that_drifts_and_a_turn_that_jumps_are_told_apart() -> None:
    gt = _square()
    legs = metrics.straight_legs(gt)
    est = gt.copy()
    a, b = legs[1]
    # Leg 2 takes on -0.3 degrees evenly; the turn after it adds +0.5 that stays.
    est[a:b + 1, 2] += np.radians(np.linspace(0.0, -0.3, b - a + 1))
    est[b + 1:, 2] += np.radians(-0.3 + 0.5)
    h = metrics.leg_headings(est, gt)
    assert h.drift_deg == pytest.approx([0.0, -0.3, 0.0, 0.0], abs=1e-9)
    # What the turn added stays to the run's last scan.
    assert h.end_deg == pytest.approx(0.2)
    assert h.turns_deg == pytest.approx([0.0, 0.5, 0.0], abs=1e-9)
    assert h.last_deg[-1] == pytest.approx(0.2, abs=1e-9)
    # Errors are wrapped: a heading a whole turn less 0.1 degrees off is 0.1 degrees off.
    wrapped = gt.copy()
    wrapped[:, 2] += 2 * np.pi - np.radians(0.1)
    assert metrics.leg_headings(wrapped, gt).first_deg[0] == pytest.approx(-0.1)
    # So are the changes: an error that goes from +179.9 to -179.9 degrees along a leg
    # (and stays) took on +0.2, not -359.8.
    flip = gt.copy()
    flip[:, 2] += np.radians(179.9)
    flip[a + 1:, 2] += np.radians(0.2)
    h = metrics.leg_headings(flip, gt)
    assert h.first_deg[1] == pytest.approx(179.9)
    assert h.last_deg[1] == pytest.approx(-179.9)
    assert h.drift_deg[1] == pytest.approx(0.2)
    assert h.drift_deg[0] == pytest.approx(0.0, abs=1e-9)
    assert h.turns_deg == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    with pytest.raises(ValueError, match="same length"):
        metrics.leg_headings(est[:-1], gt)


def test_a_corridor_mapped_askew_and_a_position_lost_along_it_are_told_apart() -> None:
    gt = _square()
    legs = metrics.straight_legs(gt)
    est = gt.copy()
    (a1, b1), (a2, _) = legs[0], legs[1]
    # Leg 1 (along +x) is driven 0.2 degrees askew: 0.2 deg x 19 m off to its left.
    t = np.arange(b1 - a1 + 1, dtype=float)
    est[a1:b1 + 1, 1] += t * math.radians(0.2)
    est[b1 + 1:, 1] += t[-1] * math.radians(0.2)
    # The turn after it loses 0.3 m along leg 2 (along +y), which stays.
    est[a2:, 1] += 0.3
    o = metrics.leg_offsets(est, gt)
    assert o.legs == legs
    assert o.cross_m[0] == pytest.approx(19 * math.radians(0.2))
    assert o.along_m[0] == pytest.approx(0.0, abs=1e-12)
    assert o.turn_along_m[0] == pytest.approx(0.3)
    assert o.turn_cross_m[0] == pytest.approx(0.0, abs=1e-12)
    assert o.along_m[1:] == pytest.approx([0.0] * 3, abs=1e-12)
    assert len(o.turn_along_m) == 3
    # Leg 3 runs along -x: an error of -0.1 m in x there is 0.1 m along it.
    est[legs[2][1], 0] -= 0.1
    assert metrics.leg_offsets(est, gt).along_m[2] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="same length"):
        metrics.leg_offsets(est[:-1], gt)
