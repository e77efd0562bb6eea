"""The bag player's odometry interpolation (`rosbag.interpolate_poses`), whole arrays at
once, against the rule written out one time at a time: the same poses to the bit."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.robot.motion_model import wrap_angle
from agents.sim.rosbag import interpolate_poses


def one_at_a_time(t: np.ndarray, poses: np.ndarray, q: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The rule: the pose at a stamp as it is; between two, linear in x and y, along the
    shorter arc in theta; outside the stamps, none (nan)."""
    out = np.full((len(q), 3), math.nan)
    inside = np.zeros(len(q), dtype=np.bool_)
    for k, tk in enumerate(q):
        hi = int(np.searchsorted(t, tk, side="right")) - 1
        if hi < 0:
            continue
        if t[hi] == tk:
            out[k], inside[k] = poses[hi], True
        elif hi + 1 < len(t):
            f = float(tk - t[hi]) / float(t[hi + 1] - t[hi])
            p0, p1 = poses[hi], poses[hi + 1]
            out[k, :2] = p0[:2] + f * (p1[:2] - p0[:2])
            out[k, 2] = float(wrap_angle(p0[2] + f * float(wrap_angle(p1[2] - p0[2]))))
            inside[k] = True
    return out, inside


@settings(max_examples=200, deadline=None)
@given(steps=st.lists(st.integers(0, 10**9), min_size=0, max_size=30),
       queries=st.lists(st.integers(-10**9, 4 * 10**10), max_size=40),
       seed=st.integers(0, 2**32 - 1))
def test_whole_arrays_give_the_rule_to_the_bit(steps: list[int], queries: list[int],
                                               seed: int) -> None:
    t = np.cumsum(np.asarray(steps, dtype=np.int64)) + 10**9
    rng = np.random.default_rng(seed)
    poses = np.column_stack([rng.normal(0, 50, (len(t), 2)), rng.uniform(-4, 4, len(t))])
    q = np.asarray(queries + list(t[::3]), dtype=np.int64)  # some at the very stamps
    got, got_in = interpolate_poses(list(t), poses, list(q))
    want, want_in = one_at_a_time(t, poses, q)
    assert np.array_equal(got_in, want_in)
    assert np.array_equal(got, want, equal_nan=True)
