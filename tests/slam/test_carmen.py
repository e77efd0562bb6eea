"""The CARMEN log player: line kinds, beam geometry, malformed lines, odometry."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from agents.robot.config import SlamConfig
from agents.robot.events import LaserScan, Odometry
from agents.robot.rbpf import RBPF
from agents.sim.carmen import (
    CarmenFormatError,
    beam_angles,
    build_log,
    format_flaser,
    parse_lines,
    read_carmen,
    synthesise_odometry,
)


def _robotlaser(n: int, pose: tuple[float, float, float], stamp: float) -> str:
    ranges = " ".join(["2.5"] * n)
    p = " ".join(str(v) for v in pose)
    return (f"ROBOTLASER1 0 -1.5708 3.14159 {math.pi / (n - 1)} 80 0.01 0 {n} {ranges} 0 "
            f"{p} {p} 0 0 0.5 0.2 0 {stamp} host {stamp}")


def test_reads_all_three_line_kinds(tmp_path: Path) -> None:
    lines = [
        "# comment",
        "PARAM robot_width 0.41 nohost 0",
        "ODOM 0.0 0.0 0.0 0 0 0 1.0 host 1.0",
        format_flaser(np.full(180, 3.0), np.array([0.0, 0, 0]), np.array([0.1, 0, 0]), 1.5),
        "ODOM 0.5 0.0 0.1 0 0 0 2.0 host 2.0",
        _robotlaser(361, (1.0, 0.0, 0.2), 2.5),
        "NEFF 29.5",
    ]
    path = tmp_path / "tiny.log.gz"
    with gzip.open(path, "wt") as f:
        f.write("\n".join(lines) + "\n")
    log = read_carmen(path)
    assert not log.corrected and log.ground_truth is None
    assert [s.ranges.shape[0] for s in log.scans] == [180, 361]
    assert len(log.odometry) == 2
    kinds = [type(e).__name__ for e in log.events()]
    assert kinds == ["Odometry", "LaserScan", "Odometry", "LaserScan"]
    first = log.scans[0]
    assert isinstance(first, LaserScan) and np.allclose(first.odom, [0.1, 0, 0])
    assert first.stamp_ns == 1_500_000_000
    assert np.isclose(log.scans[1].angles[-1], math.pi / 2, atol=1e-4)
    assert isinstance(log.odometry[1], Odometry) and np.allclose(log.odometry[1].pose,
                                                                 [0.5, 0, 0.1])
    # Same content, plain text.
    plain = tmp_path / "tiny.log"
    plain.write_text("\n".join(lines) + "\n")
    assert len(read_carmen(plain).scans) == 2


def test_beam_geometry_over_180_degrees() -> None:
    for n, res in ((180, 1.0), (181, 1.0), (360, 0.5), (361, 0.5)):
        a = np.degrees(beam_angles(n))
        assert a[0] == pytest.approx(-90.0)
        assert np.allclose(np.diff(a), res)
    assert np.degrees(beam_angles(361))[-1] == pytest.approx(90.0)


@pytest.mark.parametrize("bad, reason", [
    ("FLASER 3 1.0 2.0 0 0 0 0 0 0 1.0 host 1.0", "needs"),
    ("FLASER 3 1.0 2.0 x 0 0 0 0 0 0 1.0 host 1.0", "not a number"),
    ("ODOM 0 0 0 0 0 1.0 host 1.0", "ODOM needs 10"),
    ("FLASER three 1 2 3", "not an integer"),
])
def test_rejects_malformed_line_with_its_number(bad: str, reason: str) -> None:
    good = format_flaser(np.full(180, 3.0), np.zeros(3), np.zeros(3), 1.0)
    with pytest.raises(CarmenFormatError) as err:
        parse_lines(["PARAM a b", good, bad, good], source="x.log")
    assert err.value.line_number == 3
    assert "line 3" in str(err.value) and reason in str(err.value)


def test_corrected_log_gets_seeded_synthetic_odometry() -> None:
    truth = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.5], [2.5, 1.0, 1.0]])
    lines = [format_flaser(np.full(180, 3.0), p, p, float(k)) for k, p in enumerate(truth)]
    lasers, odoms = parse_lines(lines)
    log = build_log(lasers, odoms, noise_seed=3)
    assert log.corrected and log.ground_truth is not None
    assert np.allclose(log.ground_truth, truth, atol=1e-6)
    odom = log.odometry_at_scans
    assert np.allclose(odom[0], truth[0])
    assert not np.allclose(odom[1:], truth[1:], atol=1e-4)
    assert np.array_equal(odom, build_log(lasers, odoms, noise_seed=3).odometry_at_scans)
    assert not np.array_equal(odom, build_log(lasers, odoms, noise_seed=4).odometry_at_scans)


def test_synthetic_odometry_noise_matches_the_default_model() -> None:
    # 1 m straight steps: sigma = 0.05 * 1 + 0.01 = 0.06 m on dx and dy.
    truth = np.zeros((20001, 3))
    truth[:, 0] = np.arange(20001)
    odom = synthesise_odometry(truth, noise_seed=0)
    from agents.robot.motion_model import relative_motion
    steps = relative_motion(odom[:-1], odom[1:])
    assert np.std(steps[:, 0]) == pytest.approx(0.06, rel=0.05)
    assert np.std(steps[:, 1]) == pytest.approx(0.06, rel=0.05)
    assert np.std(steps[:, 2]) == pytest.approx(math.radians(0.2), rel=0.05)


def test_shared_log_parses(freiburg_log: Path) -> None:
    log = read_carmen(freiburg_log)
    assert log.corrected and log.beams == 360 and len(log.scans) == 292


def test_invalid_ranges_and_short_trailers_are_read() -> None:
    """Zero, negative, nan and inf ranges are invalid beams, not a malformed line; FLASER
    and ODOM lines may end at the ipc timestamp (no host, no logger time)."""
    ranges = ["nan", "0", "-1.5", "inf", "2.25"] + ["3.0"] * 175
    flaser = f"FLASER 180 {' '.join(ranges)} 1 2 0.1 1 2 0.1 7.5 host 7.5"
    short = "FLASER 180 " + " ".join(["3.0"] * 180) + " 2 2 0.1 2 2 0.1 8.5"
    lasers, odoms = parse_lines(["# a comment", flaser, "ODOM 1 2 0.1 0 0 0 7.0", short])
    assert len(lasers) == 2 and len(odoms) == 1
    r = lasers[0].ranges
    assert np.isnan(r[0]) and r[1] == 0 and r[2] == -1.5 and np.isinf(r[3]) and r[4] == 2.25
    assert lasers[1].stamp_s == 8.5 and np.allclose(lasers[1].pose, [2, 2, 0.1])
    assert odoms[0].stamp_s == 7.0
    # The filter takes such a scan: the invalid beams are skipped.
    log = build_log(lasers, odoms)
    slam = RBPF(SlamConfig(particles=3), seed=0, initial_pose=tuple(log.scans[0].odom))
    for e in log.events():
        slam.step(e)
    assert slam.scans == 2 and np.all(np.isfinite(slam.poses))
    # A non-finite pose is still an error, with the line number.
    with pytest.raises(CarmenFormatError) as err:
        parse_lines([flaser, flaser.replace(" 1 2 0.1 1 2", " nan 2 0.1 1 2")])
    assert err.value.line_number == 2


def test_robotlaser1_remissions_and_max_range() -> None:
    n = 361
    ranges = ["2.5"] * (n - 2) + ["80", "81.91"]
    line = (f"ROBOTLASER1 0 -1.5708 3.14159 {math.pi / (n - 1)} 80 0.01 1 {n} "
            f"{' '.join(ranges)} {n} {' '.join(['120'] * n)} 0.1 0 0.3 0 0 0.3 0 0 0.5 0.2 0 "
            f"4.0 host 4.0")
    lasers, _ = parse_lines([line])
    r = lasers[0].ranges
    assert len(r) == n and np.all(r[:-2] == 2.5) and np.all(np.isinf(r[-2:]))
    assert np.isclose(np.degrees(lasers[0].angles[1] - lasers[0].angles[0]), 0.5)
    assert np.allclose(lasers[0].pose, [0.1, 0, 0.3]) and lasers[0].stamp_s == 4.0
    # A remission count that does not match the values is a malformed line.
    with pytest.raises(CarmenFormatError) as err:
        parse_lines(["PARAM x y", line.replace(f" {n} 120", f" {n - 1} 120", 1)])
    assert err.value.line_number == 2


@pytest.mark.parametrize("no_return, share", [(81.91, 0.2), (80.0, 0.2), (50.0, 0.2),
                                              (50.0, 0.005)])
def test_saturated_max_reading_is_no_return(no_return: float, share: float) -> None:
    """A scanner's no-return value (its largest reading, repeated) is not a wall, even
    when few beams miss; ordinary readings up to just below it stay."""
    rng = np.random.default_rng(0)
    lines, clean = [], []
    for k in range(20):
        r = np.round(rng.uniform(0.5, 30.0, 180), 2)
        # real far walls, up to 0.3 m short of the no-return value
        r[:3] = np.round(no_return - rng.uniform(0.3, 3.0, 3), 2)
        pose = np.array([k * 0.5, 0, 0])
        clean.append(format_flaser(r, pose, pose, float(k)))
        r[rng.uniform(size=180) < share] = no_return
        lines.append(format_flaser(r, pose, pose, float(k)))
    ranges = np.concatenate([s.ranges for s in build_log(*parse_lines(lines)).scans])
    assert np.isinf(ranges).sum() >= 10
    assert np.isinf(ranges).mean() == pytest.approx(share, rel=0.5)
    assert np.all(ranges[np.isfinite(ranges)] < no_return)
    assert np.count_nonzero(ranges > no_return - 3.0) >= 50
    # A log whose largest reading is an ordinary distance keeps every reading.
    kept = np.concatenate([s.ranges for s in build_log(*parse_lines(clean)).scans])
    assert np.all(np.isfinite(kept)) and kept.max() > 29.0


def test_a_damaged_or_cut_gzip_log_is_one_line(tmp_path: Path) -> None:
    """Not a zlib traceback: `jisa slam run` and the log sessions say which file."""
    import subprocess
    import sys

    from agents.sim.carmen import UnreadableLog, read_records

    good = tmp_path / "good.log.gz"
    with gzip.open(good, "wt") as f:
        f.write("ODOM 0 0 0 0 0 0 1.0 host 1.0\n" * 2000)
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(good.read_bytes()[:200])
    bad = tmp_path / "bad.log.gz"
    bad.write_bytes(b"\x1f\x8b\x08 not really gzip")
    for path in (cut, bad):
        with pytest.raises(UnreadableLog, match="not a readable gzip file"):
            read_records(path)
        done = subprocess.run([sys.executable, "-m", "coordinator.cli.app", "slam", "run",
                               str(path)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 2 and "Traceback" not in done.stderr
        assert done.stderr.strip().splitlines()[-1].startswith(f"error: {path}")
