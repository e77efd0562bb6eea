"""A differential-drive robot driven along a path, with noisy wheel odometry.

The controller turns on the spot towards the next waypoint and drives straight
when roughly aligned (a tele-operator following a defined trajectory). The true
pose integrates the commands exactly; odometry integrates them with seeded
noise: per step, the travelled distance has std ``trans_noise*|d|``, the turn
``rot_noise*|dtheta| + drift_per_m*|d|`` plus a systematic ``rot_bias*dtheta``
(an uncalibrated wheel base).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.robot.motion_model import compose, wrap_angle

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DiffDrive:
    speed: float = 0.5  # m/s
    turn_rate: float = 0.8  # rad/s
    dt: float = 0.1  # s
    trans_noise: float = 0.03
    rot_noise: float = 0.05
    drift_per_m: float = 0.01  # rad per metre
    rot_bias: float = 0.01
    waypoint_tolerance: float = 0.05


@dataclass(frozen=True)
class Tick:
    stamp_ns: int
    truth: FloatArray
    odom: FloatArray


def drive(path: FloatArray, robot: DiffDrive, rng: np.random.Generator,
          start_heading: float | None = None) -> Iterator[Tick]:
    """Follow the waypoints (K, 2); yield the true and odometry pose every ``dt``."""
    path = np.asarray(path, dtype=np.float64)
    heading = (math.atan2(path[1, 1] - path[0, 1], path[1, 0] - path[0, 0])
               if start_heading is None else start_heading)
    truth = np.array([path[0, 0], path[0, 1], heading])
    odom = truth.copy()
    t_ns, step_ns = 0, round(robot.dt * 1e9)
    yield Tick(t_ns, truth.copy(), odom.copy())
    for target in path[1:]:
        while True:
            to = target - truth[:2]
            dist = float(np.hypot(*to))
            if dist < robot.waypoint_tolerance:
                break
            err = float(wrap_angle(math.atan2(to[1], to[0]) - truth[2]))
            max_turn = robot.turn_rate * robot.dt
            dth = float(np.clip(err, -max_turn, max_turn))
            d = min(robot.speed * robot.dt, dist) if abs(err) < 0.2 else 0.0
            truth = compose(truth, np.array([d, 0.0, dth]))
            n = rng.standard_normal(2)
            d_odo = d + n[0] * robot.trans_noise * d
            th_odo = dth * (1 + robot.rot_bias) + n[1] * (
                robot.rot_noise * abs(dth) + robot.drift_per_m * d)
            odom = compose(odom, np.array([d_odo, 0.0, th_odo]))
            t_ns += step_ns
            yield Tick(t_ns, truth.copy(), odom.copy())
