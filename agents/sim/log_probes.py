"""Degraded versions of a corrected CARMEN log, to ask how the filter would do on
logs of the same building taken with other hardware or habits (the robustness
probes of `benchmarks/slam_probes.py`, docs/results/slam-probes.md).

Each probe turns the parsed laser records (`agents.sim.carmen.LaserRecord`) into
others and may change the odometry noise model; the pose fields (the ground
truth) are kept, so the result is still a corrected log and is scored the same
way. Random probes draw from the generator they are given (seeded by the caller).

- ``half-beams``: every second beam (a 360-beam scanner read as 180 beams; the
  kept beams keep their exact angles).
- ``every-other-scan``: every second scan (twice the motion between scans).
- ``range-20m``: readings beyond 20 m become no-returns (a shorter scanner).
- ``range-noise``: Gaussian noise of 3 cm on every real reading.
- ``odometry-2x``: the synthesised odometry with twice the default noise.
- ``reversed``: the scans in reverse order (the building driven backwards).
- ``combined``: half-beams, range-20m and range-noise together.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from agents.sim.carmen import LaserRecord, OdometryNoise

Records = list[LaserRecord]
RANGE_CAP_M = 20.0
RANGE_NOISE_STD_M = 0.03


def half_beams(records: Records, rng: np.random.Generator | None = None) -> Records:
    return [replace(r, ranges=r.ranges[0::2].copy(), angles=r.angles[0::2].copy())
            for r in records]


def every_other_scan(records: Records, rng: np.random.Generator | None = None) -> Records:
    return records[0::2]


def range_cap(records: Records, rng: np.random.Generator | None = None,
              cap_m: float = RANGE_CAP_M) -> Records:
    """Readings beyond `cap_m` as no-returns (inf), as a scanner of that range logs."""
    return [replace(r, ranges=np.where(r.ranges > cap_m, math.inf, r.ranges)) for r in records]


def range_noise(records: Records, rng: np.random.Generator | None = None,
                std_m: float = RANGE_NOISE_STD_M) -> Records:
    """Gaussian noise on the real readings (finite, positive); the others stay as they
    are. Noisy readings stay above 1 cm."""
    if rng is None:
        raise ValueError("range-noise needs a random generator")
    out = []
    for r in records:
        real = np.isfinite(r.ranges) & (r.ranges > 0)
        ranges = r.ranges.copy()
        ranges[real] = np.maximum(ranges[real] + rng.normal(0.0, std_m, int(real.sum())), 0.01)
        out.append(replace(r, ranges=ranges))
    return out


def reversed_log(records: Records, rng: np.random.Generator | None = None) -> Records:
    """The scans in reverse order, stamped so that time still increases."""
    if not records:
        return []
    t0, t1 = records[0].stamp_s, records[-1].stamp_s
    return [replace(r, stamp_s=t0 + t1 - r.stamp_s) for r in reversed(records)]


def combined(records: Records, rng: np.random.Generator | None = None) -> Records:
    return range_noise(range_cap(half_beams(records)), rng)


def _doubled(noise: OdometryNoise) -> OdometryNoise:
    return OdometryNoise(2 * noise.trans_gain, 2 * noise.trans_floor_m, 2 * noise.rot_gain,
                         2 * noise.rot_floor_rad)


@dataclass(frozen=True)
class Probe:
    name: str
    transform: Callable[[Records, np.random.Generator | None], Records]
    noise: OdometryNoise = field(default_factory=OdometryNoise)


def _same(records: Records, rng: np.random.Generator | None = None) -> Records:
    return records


PROBES: dict[str, Probe] = {p.name: p for p in (
    Probe("original", _same),
    Probe("half-beams", half_beams),
    Probe("every-other-scan", every_other_scan),
    Probe("range-20m", range_cap),
    Probe("range-noise", range_noise),
    Probe("odometry-2x", _same, _doubled(OdometryNoise())),
    Probe("reversed", reversed_log),
    Probe("combined", combined),
)}
