"""The diagnostic trajectory figures of ``agents.robot.metrics``."""

from __future__ import annotations

import numpy as np
import pytest

from agents.grid.geometry import UNKNOWN, GridGeometry
from agents.robot.metrics import anchored_rmse, ate_rmse, map_scores, trajectory_scale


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


def test_anchored_rmse_counts_a_turned_frame_that_the_ate_forgives() -> None:
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    gt = np.stack([10 * np.cos(t), 6 * np.sin(t), t + np.pi / 2], axis=1)
    # The whole estimate in another frame: moved and turned, its first pose elsewhere.
    turn = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    moved = gt.copy()
    moved[:, :2] = gt[:, :2] @ turn.T + [4.0, -2.0]
    moved[:, 2] += 0.3
    assert anchored_rmse(moved, gt) < 1e-9 and ate_rmse(moved, gt) < 1e-9
    # A map frame that turned by 0.5 degrees just after the start (the first pose is
    # right): anchored at it, every point r from it is off by r * 0.5 degrees; the ATE's
    # fit forgives it all.
    drift = np.radians(0.5)
    d = np.array([[np.cos(drift), -np.sin(drift)], [np.sin(drift), np.cos(drift)]])
    askew = gt.copy()
    askew[:, :2] = (gt[:, :2] - gt[0, :2]) @ d.T + gt[0, :2]
    askew[1:, 2] += drift
    r = np.hypot(*(gt[:, :2] - gt[0, :2]).T)
    assert anchored_rmse(askew, gt) == pytest.approx(
        np.sqrt(np.mean((2 * r * np.sin(drift / 2)) ** 2)))
    assert anchored_rmse(askew, gt) > 0.05 and ate_rmse(askew, gt) < 1e-9
    with pytest.raises(ValueError, match="same non-zero length"):
        anchored_rmse(askew[:0], gt[:0])


def _two_rooms() -> tuple[np.ndarray, GridGeometry]:
    """Two 2 m x 2 m rooms side by side (walls one cell thick, 0.05 m cells)."""
    g = GridGeometry(0.0, 0.0, 0.05, 40, 80)
    walls = np.zeros((g.rows, g.cols), dtype=bool)
    walls[[0, -1], :] = True
    walls[:, [0, 40, -1]] = True
    return walls, g


def test_map_scores_mapped_recall_counts_only_the_area_the_map_covers() -> None:
    walls, g = _two_rooms()
    left = np.full(walls.shape, UNKNOWN, dtype=np.int8)  # only the left room mapped, exactly
    left[:, :41] = np.where(walls[:, :41], 100, 0)
    s = map_scores(left, g, walls, g)
    assert s.precision == 1.0
    assert 0.45 < s.recall < 0.65  # the right room's walls are missed
    assert s.recall_mapped == 1.0 and s.f1_mapped == 1.0 and s.f1 < 0.8
    # A wall drawn as free space inside the mapped area is still missed.
    hole = left.copy()
    hole[:, 0] = 0  # the left room's outer wall
    assert map_scores(hole, g, walls, g).recall_mapped < 0.9
    # Nothing known: nothing covered, nothing found.
    blank = np.full(walls.shape, UNKNOWN, dtype=np.int8)
    assert map_scores(blank, g, walls, g).recall_mapped == 0.0
