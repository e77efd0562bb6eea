"""The robustness probes change what they say and nothing else: the poses (the ground
truth) stay, random probes repeat with their seed, and a probed log still plays."""

from __future__ import annotations

import math

import numpy as np

from agents.sim.carmen import LaserRecord, OdometryNoise, beam_angles, build_log
from agents.sim.log_probes import (
    PROBES,
    combined,
    every_other_scan,
    half_beams,
    range_cap,
    range_noise,
    reversed_log,
)


def _records(n: int = 6, beams: int = 360) -> list[LaserRecord]:
    out = []
    for k in range(n):
        ranges = np.linspace(0.5, 30.0, beams)
        ranges[::50] = math.inf  # no returns
        ranges[1] = 0.0  # an invalid beam
        pose = np.array([0.5 * k, 0.1 * k, 0.05 * k])
        out.append(LaserRecord(k + 1, 10.0 + k, ranges, beam_angles(beams), pose, pose))
    return out


def test_half_beams_keeps_every_second_beam_at_its_own_angle() -> None:
    recs = _records()
    half = half_beams(recs)
    assert all(len(h.ranges) == 180 and len(h.angles) == 180 for h in half)
    np.testing.assert_array_equal(half[0].angles, recs[0].angles[0::2])
    np.testing.assert_array_equal(half[0].ranges, recs[0].ranges[0::2])
    assert [h.pose.tolist() for h in half] == [r.pose.tolist() for r in recs]


def test_range_cap_turns_only_longer_readings_into_no_returns() -> None:
    rec = _records(1)[0]
    capped = range_cap([rec])[0].ranges
    assert np.all(np.isinf(capped[rec.ranges > 20.0]))
    keep = rec.ranges <= 20.0
    np.testing.assert_array_equal(capped[keep], rec.ranges[keep])


def test_range_noise_moves_real_readings_only_and_repeats_with_its_seed() -> None:
    recs = _records(2)
    a = range_noise(recs, np.random.default_rng(3))
    b = range_noise(recs, np.random.default_rng(3))
    c = range_noise(recs, np.random.default_rng(4))
    np.testing.assert_array_equal(a[1].ranges, b[1].ranges)
    assert not np.array_equal(a[1].ranges, c[1].ranges)
    real = np.isfinite(recs[0].ranges) & (recs[0].ranges > 0)
    assert np.all(a[0].ranges[~real] == recs[0].ranges[~real])  # inf and 0 untouched
    moved = a[0].ranges[real] - recs[0].ranges[real]
    assert 0.02 < float(np.std(moved)) < 0.04 and np.all(a[0].ranges[real] >= 0.01)


def test_scan_order_probes_keep_time_increasing_and_poses_with_their_scans() -> None:
    recs = _records()
    assert [r.line for r in every_other_scan(recs)] == [1, 3, 5]
    back = reversed_log(recs)
    assert [r.line for r in back] == [6, 5, 4, 3, 2, 1]
    stamps = [r.stamp_s for r in back]
    assert stamps == sorted(stamps) and stamps[0] == recs[0].stamp_s
    assert back[0].pose.tolist() == recs[-1].pose.tolist()


def test_every_probe_gives_a_corrected_log_that_plays() -> None:
    recs = _records()
    before = [(r.ranges.copy(), r.angles.copy(), r.stamp_s) for r in recs]
    for name, probe in PROBES.items():
        probed = probe.transform(recs, np.random.default_rng(0))
        log = build_log(probed, [], corrected=True, noise=probe.noise)
        # The ground truth is the probed scans' own poses, one per scan.
        assert log.ground_truth is not None, name
        np.testing.assert_array_equal(log.ground_truth, [r.pose for r in probed], name)
        assert len(log.scans) == len(probed) > 0, name
    # The probes share one parsed log: none may change it.
    for r, (ranges, angles, stamp) in zip(recs, before, strict=True):
        np.testing.assert_array_equal(r.ranges, ranges)
        np.testing.assert_array_equal(r.angles, angles)
        assert r.stamp_s == stamp
    assert PROBES["odometry-2x"].noise == OdometryNoise(0.1, 0.02, 0.1, math.radians(0.4))
    assert len(combined(recs, np.random.default_rng(0))[0].ranges) == 180
