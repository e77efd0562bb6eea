"""The diagnostic trajectory figures of ``agents.robot.metrics``."""

from __future__ import annotations

import numpy as np
import pytest

from agents.robot.metrics import ate_rmse, trajectory_scale


def test_trajectory_scale_finds_a_shrunk_trajectory() -> None:
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    gt = np.stack([10 * np.cos(t), 6 * np.sin(t), t], axis=1)
    turn = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    est = gt.copy()
    est[:, :2] = 0.99 * gt[:, :2] @ turn.T + [4.0, -2.0]  # 1 % short, moved and turned
    scale, rmse = trajectory_scale(est, gt)
    assert abs(scale - 1 / 0.99) < 1e-9 and rmse < 1e-9
    assert ate_rmse(est, gt) > 0.05  # what the SE(2) alignment cannot take out


def test_trajectory_scale_of_a_perfect_estimate_is_one() -> None:
    gt = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 2.0, 1.0]])
    assert np.allclose(trajectory_scale(gt, gt), (1.0, 0.0))


def test_trajectory_scale_of_one_pose_is_one_and_mismatched_lengths_are_refused() -> None:
    one = np.array([[1.0, 2.0, 0.0]])
    assert trajectory_scale(one, one + 1.0) == (1.0, 0.0)
    with pytest.raises(ValueError, match="same non-zero length"):
        trajectory_scale(one, np.zeros((2, 3)))
