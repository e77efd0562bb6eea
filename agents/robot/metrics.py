"""Accuracy figures for SLAM runs.

- ``ate_rmse``: absolute trajectory error, RMSE of positions after the SE(2)
  alignment (rotation + translation, no scale; Umeyama/Horn least squares) of the
  estimate onto the ground truth.
- ``rpe``: relative pose error between scans k and k+``step`` in the spirit of
  Kümmerle et al. 2009: for each k, the estimated relative motion is compared
  with the true one, ``e = (gt_k^-1 gt_{k+s})^-1 (est_k^-1 est_{k+s})``;
  translation ``|e_xy|`` (m) and rotation ``|e_theta|`` (deg), mean and std.
- ``map_scores``: occupied-cell precision / recall / F1 of a grid against a
  ground-truth grid with a distance tolerance: a map cell is correct when a true
  occupied cell lies within ``tolerance`` of it, a true cell is found when a map
  cell lies within ``tolerance`` of it.
- ``success``: the paper's "useful map, no areas overlaying on top of each
  other". Test (on simulated worlds, where the map frame is the world frame):
  the map's precision at ``SUCCESS_TOLERANCE_M`` is at least
  ``SUCCESS_MIN_PRECISION``. A duplicated or overlaid area draws its walls a
  second time away from the true walls, so it shows up as occupied cells with
  no true wall nearby; a few stray cells from noise do not reach the threshold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from agents.robot.grid import GridGeometry
from agents.robot.motion_model import relative_motion

FloatArray = NDArray[np.float64]

SUCCESS_TOLERANCE_M = 0.3
SUCCESS_MIN_PRECISION = 0.9


def align_se2(est: FloatArray, gt: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(R, t) minimising sum |R est_xy + t - gt_xy|^2."""
    a, b = est[:, :2], gt[:, :2]
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ma).T @ (b - mb)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, d]) @ u.T
    return r, mb - r @ ma


def apply_se2(r: FloatArray, t: FloatArray, poses: FloatArray) -> FloatArray:
    out = poses.astype(np.float64).copy()
    out[:, :2] = poses[:, :2] @ r.T + t
    out[:, 2] = poses[:, 2] + math.atan2(r[1, 0], r[0, 0])
    return out


def ate_rmse(est: FloatArray, gt: FloatArray) -> float:
    if len(est) != len(gt) or len(est) == 0:
        raise ValueError("estimate and ground truth must have the same non-zero length")
    if len(est) < 2:
        return 0.0
    r, t = align_se2(est, gt)
    aligned = est[:, :2] @ r.T + t
    return float(np.sqrt(np.mean(np.sum((aligned - gt[:, :2]) ** 2, axis=1))))


@dataclass(frozen=True)
class RelativePoseError:
    trans_mean_m: float
    trans_std_m: float
    rot_mean_deg: float
    rot_std_deg: float
    pairs: int


def rpe(est: FloatArray, gt: FloatArray, step: int = 10) -> RelativePoseError:
    if len(est) != len(gt):
        raise ValueError("estimate and ground truth must have the same length")
    if len(est) <= step:
        return RelativePoseError(math.nan, math.nan, math.nan, math.nan, 0)
    d_est = relative_motion(est[:-step], est[step:])
    d_gt = relative_motion(gt[:-step], gt[step:])
    e = relative_motion(d_gt, d_est)
    trans = np.hypot(e[:, 0], e[:, 1])
    rot = np.degrees(np.abs(e[:, 2]))
    return RelativePoseError(float(trans.mean()), float(trans.std()), float(rot.mean()),
                             float(rot.std()), len(e))


@dataclass(frozen=True)
class MapScores:
    precision: float
    recall: float
    f1: float
    occupied_cells: int


def _to_truth_cells(occupied: NDArray[np.bool_], geometry: GridGeometry,
                    truth_geometry: GridGeometry) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    rows, cols = np.nonzero(occupied)
    x = geometry.x0 + (cols + 0.5) * geometry.delta
    y = geometry.y0 + (rows + 0.5) * geometry.delta
    tc = np.floor((x - truth_geometry.x0) / truth_geometry.delta).astype(np.int64)
    tr = np.floor((y - truth_geometry.y0) / truth_geometry.delta).astype(np.int64)
    return tr, tc


def map_scores(occupancy: NDArray[np.int8], geometry: GridGeometry,
               truth: NDArray[np.bool_], truth_geometry: GridGeometry,
               tolerance: float = 0.1) -> MapScores:
    """Precision/recall/F1 of the occupied cells (value 100) of ``occupancy``."""
    tr, tc = _to_truth_cells(occupancy == 100, geometry, truth_geometry)
    n = len(tr)
    inside = (tr >= 0) & (tr < truth.shape[0]) & (tc >= 0) & (tc < truth.shape[1])
    dist_truth = ndimage.distance_transform_edt(~truth) * truth_geometry.delta
    correct = np.zeros(n, dtype=bool)
    correct[inside] = dist_truth[tr[inside], tc[inside]] <= tolerance + 1e-9
    precision = float(correct.mean()) if n else 0.0
    found_map = np.zeros(truth.shape, dtype=bool)
    found_map[tr[inside], tc[inside]] = True
    dist_map = ndimage.distance_transform_edt(~found_map) * truth_geometry.delta
    true_cells = truth.sum()
    recall = float((dist_map[truth] <= tolerance + 1e-9).sum() / true_cells) if true_cells else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return MapScores(precision, recall, f1, n)


def success(occupancy: NDArray[np.int8], geometry: GridGeometry, truth: NDArray[np.bool_],
            truth_geometry: GridGeometry) -> bool:
    """The paper's success test, made precise (see the module docstring)."""
    scores = map_scores(occupancy, geometry, truth, truth_geometry, SUCCESS_TOLERANCE_M)
    return scores.occupied_cells > 0 and scores.precision >= SUCCESS_MIN_PRECISION
