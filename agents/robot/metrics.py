"""Accuracy figures for SLAM runs.

- ``ate_rmse``: absolute trajectory error, RMSE of positions after the SE(2)
  alignment (rotation + translation, no scale; Umeyama/Horn least squares) of the
  estimate onto the ground truth.
- ``anchored_rmse``: the RMSE of positions with the estimate anchored at its first pose
  (moved rigidly so that its first pose is the true first one, no fit): the error in the
  world's frame. The ATE's best fit forgives a map whose whole frame has turned; a
  supervisor laying the map over the floor plan does not, and corrects toward the world.
- ``trajectory_scale``: the scale of the similarity (Sim(2)) alignment of the
  estimate onto the ground truth, and the RMSE after it: a trajectory whose every leg
  comes out short has a scale above 1, and the part of its ATE that is that
  shortfall is what the Sim(2) RMSE leaves out. A diagnostic: the ATE is the score.
- ``rpe``: relative pose error between scans k and k+``step`` in the spirit of
  Kümmerle et al. 2009: for each k, the estimated relative motion is compared
  with the true one, ``e = (gt_k^-1 gt_{k+s})^-1 (est_k^-1 est_{k+s})``;
  translation ``|e_xy|`` (m) and rotation ``|e_theta|`` (deg), mean and std.
- ``map_scores``: occupied-cell precision / recall / F1 of a grid against a
  ground-truth grid with a distance tolerance: a map cell is correct when a true
  occupied cell lies within ``tolerance`` of it, a true cell is found when a map
  cell lies within ``tolerance`` of it. Recall (and so F1) is over the whole floor
  plan, rooms the robot never saw included. ``recall_mapped`` and ``f1_mapped`` count
  only the true cells within ``tolerance`` of a cell the map knows (free or occupied):
  of the walls in the area the map covers, how many it found, so that a robot driven
  round one loop of a larger building is judged by what it could have mapped. A wall
  the map draws as free space is still missed; a wall beyond its frontier is not
  counted.
- ``success``: the paper's "useful map, no areas overlaying on top of each
  other". An area is drawn twice exactly when the robot comes back to a place it
  has mapped before and its estimate of where it is *relative to its earlier
  visit* is wrong; slow global drift bends a map but does not overlay it. Test:
  for every revisit, a pair of scans (i, j) at least ``REVISIT_MIN_GAP`` scans
  apart whose true poses are within ``REVISIT_RADIUS_M``, compare the estimated
  relative pose est_i^-1 est_j with the true one; the run succeeds when no
  revisit is off by more than ``OVERLAY_TRANS_M`` or ``OVERLAY_ROT_DEG`` (the
  offset at which a wall is visibly doubled). A run without revisits succeeds
  when its map precision (below) is at least ``SUCCESS_MIN_PRECISION`` at
  ``OVERLAY_TRANS_M``. It needs ground truth (simulated worlds, corrected logs).
- ``straight_legs`` and ``leg_headings``: where a trajectory's heading goes wrong.
  The legs are the runs of scans between the true path's turns. Per leg, the heading
  error (estimate minus truth, not aligned: a run starts at the true pose) at its first
  and last scan, and so how much of it the leg took on and how much each turn did.
- ``leg_offsets``: the same for the position error, split along and across each leg.
  Across a corridor the side walls pin the robot to the *map*, so a leg's cross-track
  error is the heading its map was drawn at, times its length: it tells a corridor
  mapped askew from a position lost along it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from agents.grid.geometry import OCCUPIED, UNKNOWN, GridGeometry
from agents.robot.motion_model import compose, relative_motion, wrap_angle

FloatArray = NDArray[np.float64]

OVERLAY_TRANS_M = 0.3
OVERLAY_ROT_DEG = 3.0
REVISIT_RADIUS_M = 2.0
REVISIT_MIN_GAP = 50
SUCCESS_MIN_PRECISION = 0.9
#: The second SLAM round's targets on corrected logs at 30 particles with the default
#: odometry noise (docs/slam.md, "Targets"): what the probes judge and the plots draw.
TARGET_ATE_M = 0.10
TARGET_RPE10_M = 0.08


def align_se2(est: FloatArray, gt: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(R, t) minimising sum |R est_xy + t - gt_xy|^2."""
    a, b = est[:, :2], gt[:, :2]
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ma).T @ (b - mb)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, d]) @ u.T
    return r, mb - r @ ma


def trajectory_scale(est: FloatArray, gt: FloatArray) -> tuple[float, float]:
    """(scale, RMSE m) of the least-squares similarity alignment of the estimate's
    positions onto the ground truth's (Umeyama 1991); (1, 0) for a single pose, as
    ``ate_rmse`` gives 0 there."""
    if len(est) != len(gt) or len(est) == 0:
        raise ValueError("estimate and ground truth must have the same non-zero length")
    if len(est) < 2:
        return 1.0, 0.0
    a, b = est[:, :2], gt[:, :2]
    ca, cb = a - a.mean(axis=0), b - b.mean(axis=0)
    spread = float(np.sum(ca ** 2))
    if spread == 0.0:
        return 1.0, float(np.sqrt(np.mean(np.sum(cb ** 2, axis=1))))
    u, sv, vt = np.linalg.svd(ca.T @ cb)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, d]) @ u.T
    scale = float((sv[0] + d * sv[1]) / spread)
    aligned = scale * ca @ r.T + b.mean(axis=0)
    return scale, float(np.sqrt(np.mean(np.sum((aligned - b) ** 2, axis=1))))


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


def anchored_rmse(est: FloatArray, gt: FloatArray) -> float:
    """RMSE (m) of the positions of ``est`` against ``gt`` (both (K, 3)) once ``est`` is
    moved rigidly so that its first pose is ``gt``'s (module docstring)."""
    if len(est) != len(gt) or len(est) == 0:
        raise ValueError("estimate and ground truth must have the same non-zero length")
    anchored = compose(gt[0], relative_motion(est[0], est))
    return float(np.sqrt(np.mean(np.sum((anchored[:, :2] - gt[:, :2]) ** 2, axis=1))))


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
    recall_mapped: float = 0.0
    f1_mapped: float = 0.0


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
    """Precision/recall/F1 of the occupied cells of ``occupancy``, over the whole plan
    and over the area the map covers (module docstring)."""
    tr, tc = _to_truth_cells(occupancy == OCCUPIED, geometry, truth_geometry)
    n = len(tr)
    inside = (tr >= 0) & (tr < truth.shape[0]) & (tc >= 0) & (tc < truth.shape[1])
    correct = np.zeros(n, dtype=bool)
    correct[inside] = _near(truth, truth_geometry, tolerance)[tr[inside], tc[inside]]
    precision = float(correct.mean()) if n else 0.0
    found_map = np.zeros(truth.shape, dtype=bool)
    found_map[tr[inside], tc[inside]] = True
    true_cells = truth.sum()
    found = _near(found_map, truth_geometry, tolerance)[truth]
    recall = float(found.sum() / true_cells) if true_cells else 0.0
    # The area the map covers: the true cells within tolerance of a known cell.
    kr, kc = _to_truth_cells(occupancy != UNKNOWN, geometry, truth_geometry)
    kin = (kr >= 0) & (kr < truth.shape[0]) & (kc >= 0) & (kc < truth.shape[1])
    known = np.zeros(truth.shape, dtype=bool)
    known[kr[kin], kc[kin]] = True
    covered = _near(known, truth_geometry, tolerance)[truth]
    recall_mapped = float(found[covered].mean()) if covered.any() else 0.0
    return MapScores(precision, recall, _f1(precision, recall), n, recall_mapped,
                     _f1(precision, recall_mapped))


def _near(cells: NDArray[np.bool_], g: GridGeometry, tolerance: float) -> NDArray[np.bool_]:
    """The cells within ``tolerance`` of a True one (none when there is none: the
    distance transform of a grid without a zero is not defined)."""
    if not cells.any():
        return np.zeros(cells.shape, dtype=bool)
    return np.asarray(ndimage.distance_transform_edt(~cells) * g.delta <= tolerance + 1e-9)


def _f1(precision: float, recall: float) -> float:
    return 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0


@dataclass(frozen=True)
class OverlayCheck:
    revisits: int
    worst_trans_m: float
    worst_rot_deg: float

    @property
    def overlaid(self) -> bool:
        return self.worst_trans_m > OVERLAY_TRANS_M or self.worst_rot_deg > OVERLAY_ROT_DEG


def overlay_check(est: FloatArray, gt: FloatArray) -> OverlayCheck:
    """Worst relative-pose error over all revisits (see the module docstring)."""
    k = len(gt)
    i, j = np.triu_indices(k, REVISIT_MIN_GAP)
    close = np.hypot(gt[i, 0] - gt[j, 0], gt[i, 1] - gt[j, 1]) <= REVISIT_RADIUS_M
    i, j = i[close], j[close]
    if len(i) == 0:
        return OverlayCheck(0, 0.0, 0.0)
    e = relative_motion(relative_motion(gt[i], gt[j]), relative_motion(est[i], est[j]))
    return OverlayCheck(len(i), float(np.hypot(e[:, 0], e[:, 1]).max()),
                        float(np.degrees(np.abs(e[:, 2])).max()))


def success(est: FloatArray, gt: FloatArray, map_precision: float | None = None) -> bool:
    """The paper's success test, made precise (see the module docstring)."""
    check = overlay_check(est, gt)
    if check.revisits == 0:
        return map_precision is None or map_precision >= SUCCESS_MIN_PRECISION
    return not check.overlaid


#: ``straight_legs``: a scan turns when the true heading changes by more than this to
#: the next scan; a leg is a run of at least ``LEG_MIN_SCANS`` scans that do not.
LEG_TURN_RAD = math.radians(5.0)
LEG_MIN_SCANS = 10


def straight_legs(gt: FloatArray, turn_rad: float = LEG_TURN_RAD,
                  min_scans: int = LEG_MIN_SCANS) -> list[tuple[int, int]]:
    """(first, last) scan index of each straight leg of the true path ``gt`` (K, 3), in
    order: the runs of scans whose true heading changes by at most ``turn_rad`` to the
    next, at least ``min_scans`` long (and at least two). The test is scan to scan: a
    curve gentler than ``turn_rad`` per scan counts as straight."""
    if len(gt) < 2:
        return []
    step = np.abs(wrap_angle(np.diff(gt[:, 2])))
    # straight[k]: no turn between scan k and k + 1.
    straight = np.concatenate([step <= turn_rad, [False]])
    edges = np.diff(np.concatenate([[0], straight.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    # A run of straight steps k..e-1 spans scans k..e.
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True) if b - a + 1 >= min_scans]


@dataclass(frozen=True)
class LegHeadings:
    """Heading errors (degrees, estimate minus truth, in [-180, 180)) per straight leg:
    at its first and last scan; ``drift`` = last - first (what the leg took on),
    ``turns`` the change from each leg's last scan to the next one's first (what the turn
    between took on, with any stretch too short to be a leg); both changes wrapped as
    well. ``end_deg``: the error at the run's last scan (after the last leg: a run that
    closes its loop there shows whether a last leg's error stayed)."""

    legs: list[tuple[int, int]]
    first_deg: list[float]
    last_deg: list[float]
    drift_deg: list[float]
    turns_deg: list[float]
    end_deg: float


def leg_headings(est: FloatArray, gt: FloatArray,
                 legs: list[tuple[int, int]] | None = None) -> LegHeadings:
    """The heading error of ``est`` against ``gt`` (both (K, 3), scan by scan, in the
    same frame: not aligned) leg by leg (``straight_legs(gt)`` unless given)."""
    if len(est) != len(gt):
        raise ValueError("estimate and ground truth must have the same length")
    legs = straight_legs(gt) if legs is None else legs
    err = wrap_angle(est[:, 2] - gt[:, 2])
    first = err[[a for a, _ in legs]]
    last = err[[b for _, b in legs]]

    def deg(rad: FloatArray) -> list[float]:
        return [float(x) for x in np.degrees(rad)]

    return LegHeadings(legs, deg(first), deg(last), deg(wrap_angle(last - first)),
                       deg(wrap_angle(first[1:] - last[:-1])),
                       float(np.degrees(err[-1])) if len(err) else 0.0)


@dataclass(frozen=True)
class LegOffsets:
    """Position errors (m, estimate minus truth, not aligned) per straight leg, in the
    leg's true frame at its first scan: ``along_m`` and ``cross_m`` the change over the
    leg (last scan minus first) along its direction and to its left; ``turn_along_m``
    and ``turn_cross_m`` the change from each leg's last scan to the next one's first, in
    the next leg's frame (what the turn between took on)."""

    legs: list[tuple[int, int]]
    along_m: list[float]
    cross_m: list[float]
    turn_along_m: list[float]
    turn_cross_m: list[float]


def leg_offsets(est: FloatArray, gt: FloatArray,
                legs: list[tuple[int, int]] | None = None) -> LegOffsets:
    """The position error of ``est`` against ``gt`` (both (K, 3), scan by scan, in the
    same frame: not aligned) leg by leg (``straight_legs(gt)`` unless given), split
    along and across each leg's true direction."""
    if len(est) != len(gt):
        raise ValueError("estimate and ground truth must have the same length")
    legs = straight_legs(gt) if legs is None else legs
    err = np.zeros_like(gt)
    err[:, :2] = est[:, :2] - gt[:, :2]

    def split(start: list[int], end: list[int], frame: list[int]) -> tuple[list[float],
                                                                             list[float]]:
        """The change of the error from ``start`` to ``end`` scans, along and to the left
        of the true heading at the ``frame`` scans."""
        axes = np.zeros((len(frame), 3))
        axes[:, 2] = gt[frame, 2]
        rel = relative_motion(axes, err[end] - err[start])
        return [float(v) for v in rel[:, 0]], [float(v) for v in rel[:, 1]]

    firsts, lasts = [a for a, _ in legs], [b for _, b in legs]
    along, cross = split(firsts, lasts, firsts)
    turn_along, turn_cross = split(lasts[:-1], firsts[1:], firsts[1:])
    return LegOffsets(legs, along, cross, turn_along, turn_cross)
