"""GMapping's odometry motion model, vectorised over particles.

The odometry increment between two readings is taken in the frame of the older
reading, perturbed per particle with zero-mean Gaussian noise whose standard
deviation grows with the motion (GMapping ``MotionModel::drawFromMotion``):

    sigma_x  = srr*|dx| + str*|dtheta| + 0.3*srr*|dy|
    sigma_y  = srr*|dy| + str*|dtheta| + 0.3*srr*|dx|
    sigma_th = stt*|dtheta| + srt*sqrt(dx^2 + dy^2)

and composed onto each particle's pose.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def wrap_angle(theta: FloatArray | float) -> FloatArray:
    return np.asarray((np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi, dtype=np.float64)


def relative_motion(old: FloatArray, new: FloatArray) -> FloatArray:
    """Pose of ``new`` in the frame of ``old`` (both (..., 3) arrays: x, y, theta)."""
    d = new[..., :2] - old[..., :2]
    c, s = np.cos(old[..., 2]), np.sin(old[..., 2])
    out = np.empty(np.broadcast_shapes(old.shape, new.shape), dtype=np.float64)
    out[..., 0] = c * d[..., 0] + s * d[..., 1]
    out[..., 1] = -s * d[..., 0] + c * d[..., 1]
    out[..., 2] = wrap_angle(new[..., 2] - old[..., 2])
    return out


def compose(pose: FloatArray, delta: FloatArray) -> FloatArray:
    """``pose (+) delta``: apply a robot-frame increment to world poses (..., 3)."""
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    out = np.empty(np.broadcast_shapes(pose.shape, delta.shape), dtype=np.float64)
    out[..., 0] = pose[..., 0] + c * delta[..., 0] - s * delta[..., 1]
    out[..., 1] = pose[..., 1] + s * delta[..., 0] + c * delta[..., 1]
    out[..., 2] = wrap_angle(pose[..., 2] + delta[..., 2])
    return out


def draw_from_motion(
    poses: FloatArray,
    odom_old: FloatArray,
    odom_new: FloatArray,
    srr: float,
    srt: float,
    str_: float,
    stt: float,
    rng: np.random.Generator,
) -> FloatArray:
    """Sample each particle's new pose given the odometry step ``odom_old -> odom_new``."""
    delta = relative_motion(np.asarray(odom_old, dtype=np.float64),
                            np.asarray(odom_new, dtype=np.float64))
    noise = rng.standard_normal((poses.shape[0], 3)) * motion_sigma(delta, srr, srt, str_, stt)
    return compose(poses, delta[None, :] + noise)


def motion_sigma(delta: FloatArray, srr: float, srt: float, str_: float, stt: float
                 ) -> FloatArray:
    """Standard deviations (x, y, theta) of the noise on an odometry step ``delta``
    (its own frame; the module docstring's formulas)."""
    dx, dy, dth = abs(float(delta[0])), abs(float(delta[1])), abs(float(delta[2]))
    sxy = 0.3 * srr
    return np.array([
        srr * dx + str_ * dth + sxy * dy,
        srr * dy + str_ * dth + sxy * dx,
        stt * dth + srt * float(np.hypot(dx, dy)),
    ])
