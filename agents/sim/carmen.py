"""CARMEN log player: FLASER, ROBOTLASER1 and ODOM lines, plain or gzipped.

Line formats (CARMEN logger):

    FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_ts host logger_ts
    ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode
        n r1..rn m e1..em laser_x laser_y laser_theta robot_x robot_y robot_theta
        tv rv forward_safety side_safety turn_axis ipc_ts host logger_ts
    ODOM x y theta tv rv accel ipc_ts host logger_ts

Other message kinds (PARAM, SYNC, NEFF, comments...) are skipped; a line of a
known kind that does not parse raises ``CarmenFormatError`` with its line number.

What real logs contain and the player accepts: ranges that are zero, negative,
``nan`` or ``inf`` (invalid beams: the filter skips them; pose and time fields
must still be finite); the trailing ``host logger_ts`` fields missing (FLASER and
ODOM then end at ``ipc_ts``); ROBOTLASER1 remission values. **No-return
readings**: a scanner reports a beam that hits nothing as its maximum reading
(a SICK at 80 m says 81.91, others 80.0 or 50.0), which FLASER does not flag.
Read as a range it would be a wall at that distance all around the robot, so
the player turns such readings into ``inf`` (no return): readings at or above
ROBOTLASER1's ``max_range`` field, and in FLASER lines the log's largest reading
when it is a spike at the top of the range distribution: at least
``NO_RETURN_MIN_COUNT`` beams read exactly it, over ``NO_RETURN_SPIKE`` times as
many as read any other single value in the ``NO_RETURN_BAND`` m below it (real
distances spread over many values; a no-return value piles up on one number).

FLASER beams span 180 degrees from -90 degrees with GMapping's resolution
(1 degree for 180/181 beams, 0.5 degree for 360/361, generally pi/n for even n,
pi/(n-1) for odd n).

"Corrected" logs hold an optimised trajectory in their pose fields and no real
odometry. For them the player keeps the poses as ground truth and synthesises
odometry: the ground-truth step in the robot frame (dx, dy, dtheta) gets
Gaussian noise of std ``0.05*|d| + 0.01`` m on dx and dy (|d| the step length)
and ``0.05*|dtheta| + 0.2 deg`` on dtheta, drawn from ``noise_seed``.
A log counts as corrected when every FLASER's odometry equals its pose (or when
asked explicitly).
"""

from __future__ import annotations

import gzip
import math
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from agents.robot.events import LaserScan, Odometry
from agents.robot.motion_model import compose, relative_motion

FloatArray = NDArray[np.float64]


class CarmenFormatError(ValueError):
    """A line of a known CARMEN message kind that does not parse."""

    def __init__(self, line_number: int, reason: str, source: str = "<log>") -> None:
        super().__init__(f"{source}: line {line_number}: {reason}")
        self.line_number = line_number
        self.reason = reason


class UnreadableLog(ValueError):
    """The log file itself cannot be read (a damaged or cut compressed file)."""

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.reason = reason


@dataclass(frozen=True)
class OdometryNoise:
    """The issue's default noise model for synthesised odometry."""

    trans_gain: float = 0.05
    trans_floor_m: float = 0.01
    rot_gain: float = 0.05
    rot_floor_rad: float = math.radians(0.2)


@dataclass(frozen=True)
class LaserRecord:
    line: int
    stamp_s: float
    ranges: FloatArray
    angles: FloatArray
    pose: FloatArray  # the log's pose field (laser pose; ground truth in corrected logs)
    odom: FloatArray  # the log's odometry field


@dataclass(frozen=True)
class OdomRecord:
    line: int
    stamp_s: float
    pose: FloatArray


@dataclass(frozen=True)
class CarmenLog:
    """A parsed log, ready to play: the events and, if corrected, the ground truth."""

    scans: list[LaserScan]
    odometry: list[Odometry]
    ground_truth: FloatArray | None  # (len(scans), 3) or None
    corrected: bool
    beams: int

    def events(self) -> Iterator[LaserScan | Odometry]:
        """Scans and odometry in time order (odometry first on equal stamps)."""
        items: list[tuple[int, int, LaserScan | Odometry]] = [
            (o.stamp_ns, 0, o) for o in self.odometry] + [(s.stamp_ns, 1, s) for s in self.scans]
        items.sort(key=lambda t: (t[0], t[1]))
        for _, _, event in items:
            yield event

    @property
    def odometry_at_scans(self) -> FloatArray:
        return np.array([s.odom for s in self.scans])


#: A log's largest FLASER reading is a no-return value when at least this many beams
#: read exactly it, over ``NO_RETURN_SPIKE`` times as many as read any other single
#: value within ``NO_RETURN_BAND`` m below it.
NO_RETURN_MIN_COUNT = 10
NO_RETURN_SPIKE = 3
NO_RETURN_BAND = 1.0


def beam_angles(n: int) -> FloatArray:
    res = math.pi / n if n % 2 == 0 else math.pi / (n - 1)
    return np.asarray(-math.pi / 2 + np.arange(n) * res, dtype=np.float64)


def _floats(tokens: list[str], line: int, source: str) -> list[float]:
    try:
        values = [float(t) for t in tokens]
    except ValueError as exc:
        raise CarmenFormatError(line, f"not a number: {exc}", source) from None
    if not all(math.isfinite(v) for v in values):
        raise CarmenFormatError(line, "non-finite number", source)
    return values


def _ranges(tokens: list[str], line: int, source: str) -> FloatArray:
    """Range readings: any float, ``nan`` and ``inf`` included (invalid beams)."""
    try:
        return np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError as exc:
        raise CarmenFormatError(line, f"not a number: {exc}", source) from None


def _count(token: str, line: int, source: str) -> int:
    try:
        n = int(token)
    except ValueError:
        raise CarmenFormatError(line, f"beam count {token!r} is not an integer", source) from None
    if n <= 0:
        raise CarmenFormatError(line, f"beam count {n} must be positive", source)
    return n


def parse_lines(lines: Iterable[str], source: str = "<log>") -> tuple[
        list[LaserRecord], list[OdomRecord]]:
    lasers: list[LaserRecord] = []
    odoms: list[OdomRecord] = []
    for number, raw in enumerate(lines, start=1):
        tok = raw.split()
        if not tok:
            continue
        kind = tok[0]
        if kind == "FLASER":
            if len(tok) < 2:
                raise CarmenFormatError(number, "FLASER without a beam count", source)
            n = _count(tok[1], number, source)
            # ranges, pose, odometry, ipc_ts, host, logger_ts (or without the last two)
            if len(tok) not in (2 + n + 9, 2 + n + 7):
                raise CarmenFormatError(
                    number, f"FLASER with {n} beams needs {2 + n + 9} fields ({2 + n + 7} "
                    f"without host and logger time), got {len(tok)}", source)
            ranges = _ranges(tok[2:2 + n], number, source)
            v = _floats(tok[2 + n:2 + n + 7], number, source)
            lasers.append(LaserRecord(number, v[6], ranges, beam_angles(n),
                                      np.array(v[0:3]), np.array(v[3:6])))
        elif kind == "ROBOTLASER1":
            if len(tok) < 9:
                raise CarmenFormatError(number, "ROBOTLASER1 too short", source)
            head = _floats(tok[1:8], number, source)
            n = _count(tok[8], number, source)
            if len(tok) < 9 + n + 1:
                raise CarmenFormatError(number, f"ROBOTLASER1 with {n} beams is too short",
                                        source)
            m = _count(tok[9 + n], number, source) if tok[9 + n] != "0" else 0
            expected = 9 + n + 1 + m + 14
            if len(tok) != expected:
                raise CarmenFormatError(
                    number, f"ROBOTLASER1 needs {expected} fields, got {len(tok)}", source)
            ranges = _ranges(tok[9:9 + n], number, source)
            _ranges(tok[10 + n:10 + n + m], number, source)  # remissions: numbers, unused
            rest = tok[10 + n + m:]
            tail = _floats(rest[:12], number, source)
            start, _fov, res, max_range = head[1], head[2], head[3], head[4]
            if max_range > 0:
                ranges[ranges >= max_range] = math.inf  # no return
            angles = np.asarray(start + np.arange(n) * res, dtype=np.float64)
            lasers.append(LaserRecord(number, tail[11], ranges, angles, np.array(tail[0:3]),
                                      np.array(tail[3:6])))
        elif kind == "ODOM":
            # x y theta tv rv accel ipc_ts host logger_ts (or without the last two)
            if len(tok) not in (10, 8):
                raise CarmenFormatError(number, f"ODOM needs 10 fields (8 without host and "
                                        f"logger time), got {len(tok)}", source)
            v = _floats(tok[1:8], number, source)
            odoms.append(OdomRecord(number, v[6], np.array(v[0:3])))
    return lasers, odoms


def synthesise_odometry(truth: FloatArray, noise_seed: int = 0,
                        noise: OdometryNoise | None = None) -> FloatArray:
    """Noisy odometry (K, 3) from ground-truth poses (K, 3), starting at truth[0]."""
    noise = noise or OdometryNoise()
    rng = np.random.default_rng(noise_seed)
    odom = np.empty_like(truth)
    if len(truth) == 0:
        return odom
    odom[0] = truth[0]
    steps = relative_motion(truth[:-1], truth[1:])
    draws = rng.standard_normal((len(steps), 3))
    for k, step in enumerate(steps):
        length = math.hypot(step[0], step[1])
        sigma_t = noise.trans_gain * length + noise.trans_floor_m
        sigma_r = noise.rot_gain * abs(step[2]) + noise.rot_floor_rad
        noisy = step + draws[k] * np.array([sigma_t, sigma_t, sigma_r])
        odom[k + 1] = compose(odom[k], noisy)
    return odom


def build_log(lasers: list[LaserRecord], odoms: list[OdomRecord], *, noise_seed: int = 0,
              corrected: bool | None = None, noise: OdometryNoise | None = None) -> CarmenLog:
    if not lasers:
        raise ValueError("the log has no laser scans (FLASER or ROBOTLASER1 lines)")
    lasers = mark_no_return(lasers)
    if corrected is None:
        corrected = all(np.allclose(r.pose, r.odom) for r in lasers)
    stamps = _monotone([r.stamp_s for r in lasers])
    if corrected:
        truth = np.array([r.pose for r in lasers])
        odom = synthesise_odometry(truth, noise_seed, noise)
        scans = [LaserScan(t, r.ranges, r.angles, o) for t, r, o in zip(stamps, lasers, odom,
                                                                        strict=True)]
        # Logged odometry of a corrected log is not odometry: ignore it.
        return CarmenLog(scans, [], truth, True, len(lasers[0].ranges))
    scans = [LaserScan(t, r.ranges, r.angles, r.odom) for t, r in zip(stamps, lasers,
                                                                      strict=True)]
    odo_stamps = _monotone([o.stamp_s for o in odoms])
    odometry = [Odometry(t, o.pose) for t, o in zip(odo_stamps, odoms, strict=True)]
    return CarmenLog(scans, odometry, None, False, len(lasers[0].ranges))


def mark_no_return(lasers: list[LaserRecord]) -> list[LaserRecord]:
    """The records with the log's no-return reading (see the module docstring) as inf."""
    finite = [r.ranges[np.isfinite(r.ranges)] for r in lasers]
    values = np.concatenate(finite) if finite else np.zeros(0)
    if len(values) == 0:
        return lasers
    top = float(values.max())
    at_top = np.count_nonzero(values == top)
    band = values[(values >= top - NO_RETURN_BAND) & (values < top)]
    neighbour = int(np.unique(band, return_counts=True)[1].max()) if len(band) else 0
    if top <= 0 or at_top < NO_RETURN_MIN_COUNT or at_top <= NO_RETURN_SPIKE * neighbour:
        return lasers
    out = []
    for r in lasers:
        ranges = np.where(r.ranges == top, math.inf, r.ranges)
        out.append(LaserRecord(r.line, r.stamp_s, ranges, r.angles, r.pose, r.odom))
    return out


def _monotone(seconds: list[float]) -> list[int]:
    out: list[int] = []
    last = 0
    for s in seconds:
        last = max(last, round(s * 1e9))
        out.append(last)
    return out


def read_records(path: str | Path) -> tuple[list[LaserRecord], list[OdomRecord]]:
    """The laser and odometry records of a CARMEN log (``.gz`` or plain)."""
    p = Path(path)
    opener = gzip.open if p.suffix == ".gz" else open
    try:
        with opener(p, "rt", encoding="utf-8", errors="replace") as f:
            return parse_lines(f, source=p.name)
    except (zlib.error, gzip.BadGzipFile, EOFError) as exc:  # a damaged or cut .gz
        raise UnreadableLog(p, f"not a readable gzip file ({exc or 'cut short'})") from None


def read_carmen(path: str | Path, *, noise_seed: int = 0, corrected: bool | None = None,
                noise: OdometryNoise | None = None) -> CarmenLog:
    """Read a CARMEN log (``.gz`` or plain) and prepare its events."""
    lasers, odoms = read_records(path)
    return build_log(lasers, odoms, noise_seed=noise_seed, corrected=corrected, noise=noise)


def format_flaser(ranges: FloatArray, pose: FloatArray, odom: FloatArray, stamp_s: float) -> str:
    """One FLASER line (used to write small logs from the simulator)."""
    r = " ".join(f"{v:.3f}" for v in ranges)
    p = " ".join(f"{v:.6f}" for v in pose)
    o = " ".join(f"{v:.6f}" for v in odom)
    return f"FLASER {len(ranges)} {r} {p} {o} {stamp_s:.6f} sim {stamp_s:.6f}"


def format_odom(pose: FloatArray, stamp_s: float) -> str:
    p = " ".join(f"{v:.6f}" for v in pose)
    return f"ODOM {p} 0 0 0 {stamp_s:.6f} sim {stamp_s:.6f}"
