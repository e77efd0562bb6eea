"""GMapping-style scan matching and scan likelihood, batched over particles.

Score (GMapping ``ScanMatcher::score``): a beam that ends within ``kernel_size``
cells of an occupied cell scores ``exp(-d**2 / sigma)`` with ``d`` the distance
from the end point to that cell's mean hit position; the scan's score is the sum.

The free-cell test only in the likelihood. GMapping also asks that a cell a
little before the matched cell be free. We test the point ``sqrt(2)`` cells back
along the beam, and in the *score* that made the hill climb biased: a beam ending
2-3 cm beyond a wall has its free point inside the wall's occupied cells and
scores 0, one ending as far short of it still scores. With a forward-looking
180-degree scanner every wall ahead then pulls the pose back: hill-climbing from
the true pose in a map built from the true poses moved it 2.5-3.1 cm backwards per
scan (the shared log, the simulated arena and loop); with the score free of the
test 0.3-1.1 cm (docs/slam.md). (As GMapping's code computes that point,
``r - delta * freeDelta`` with ``freeDelta = delta * freeCellRatio`` and then
``world2map`` of the difference used as a cell offset, its test compares against a
cell unrelated to the beam.) The *likelihood* keeps the test: a beam that ends
behind a wall is evidence against the particle, and without it the weights of
particles on the simulated loop stayed so even that the one consistent at the loop
closure was not picked (worse revisit errors). So the climb costs one field gather
per beam and candidate, and only the weighting (once per particle) two.

Two variants, options measured but not the default
(docs/results/slam-free-test-variants.md): ``symmetric``
(``SlamConfig.symmetric_free_test``) tests as GMapping's score loop does, per kernel
offset: the cell at that offset from the end point must be occupied and the free
point's cell moved by the same offset not occupied; the nearest passing cell counts. It
reads a 3 x 3 occupancy mask per cell (``ParticleMaps.nmask``) at the end and the free
point, so it costs the same two gathers as the one-point test.
The two-stage climb (``SlamConfig.unbiased_refine``, ``match``) climbs with
the one-point test and weights there; a second climb without it, from the same starts
(``refine_from_start``), gives the pose.

Line refinement (``SlamConfig.line_refine``, ``refine_lines``): after the climbs,
Gauss-Newton steps pull each beam's end toward its matched cell's mean hit position
along the normal of the surface it hit, taken from the scan itself
(``scan_normals``, across the longest line of ends that fits, up to
``line_normal_span`` beams either side); the fusion with the motion prior then uses
that refinement's information (``fuse_information``) in place of ``fuse_motion_prior``'s parabola.
With ``SlamConfig.weak_search`` (``weak_search``) the information along the weakest
direction of that refinement comes from a correlative search along it instead.

Likelihood (``likelihoodAndScore``): each beam adds ``-d**2 / lsigma``, or
``nullLikelihood / lsigma`` (nullLikelihood = -0.5) when nothing is found.

Fast evaluation: instead of searching the kernel for every beam of every
candidate pose, each particle map carries a *kernel field* (``ParticleMaps.field``,
kept up to date incrementally by the map update): per cell, the offset of the
nearest occupied cell within the kernel. A candidate pose then costs one field
gather per beam (at the end point; the likelihood one more, at the free point),
and ``d`` is measured to the mean hit position of that occupied cell
(``ParticleMaps.mean``, as GMapping's per-cell hit sums).

Optimisation (``ScanMatcher::optimize``): hill climbing over the six moves
+-lstep in x, y and +-astep in theta; when no move improves the score the steps
are halved, up to ``iterations`` times. Each particle climbs on its own.

The per-beam arithmetic and the climb run compiled (``match_kernel``, numba), the
particles shared among one thread per core; this module decides what is scored
(which beams, which free-cell test, which poses) and the kernels evaluate it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from agents.grid.geometry import GridGeometry
from agents.robot.config import SlamConfig
from agents.robot.match_kernel import (
    FREE_LIKELIHOOD,
    FREE_NONE,
    FREE_SCORE,
    FREE_SYMMETRIC,
    Maps,
    by_rows,
    climb,
    evaluate_poses,
    weak_profile,
)
from agents.robot.match_kernel import refine_lines as _refine_lines_kernel
from agents.robot.particle_maps import ParticleMaps

FloatArray = NDArray[np.float64]
NULL_LIKELIHOOD = -0.5
FREE_CELL_RATIO = float(np.sqrt(2.0))

# Bit length of a 9-bit kernel mask (ParticleMaps.nmask): the code of its nearest cell.
_BIT_LENGTH = np.array([int(m).bit_length() for m in range(512)], dtype=np.uint8)



@dataclass(frozen=True)
class Beams:
    """The beams of one scan used for matching, in the sensor frame."""

    hit_xy: FloatArray  # (B, 2) end points of beams shorter than the usable range
    # (B, 2) points sqrt(2) cells before the end: the likelihood's free-cell test
    free_xy: FloatArray | None = None
    # The rows the hill climbs score (``SlamConfig.climb_beam_spacing``); None: all.
    climb_rows: NDArray[np.int64] | None = None

    @staticmethod
    def from_scan(ranges: FloatArray, angles: FloatArray, cfg: SlamConfig) -> Beams:
        hits = (ranges > 0) & (ranges < cfg.max_urange) & np.isfinite(ranges)
        keep = hits.copy()
        every = cfg.lskip + 1
        if cfg.lskip > 0:
            skip = np.zeros_like(keep)
            skip[::every] = True
            keep &= skip
        r, a = ranges[keep], angles[keep]
        direction = np.stack([np.cos(a), np.sin(a)], axis=1)
        free_r = r - cfg.delta * FREE_CELL_RATIO
        if cfg.graze_margin > 0:
            # The cell tested free is one the beam has cleared: the margins of the map
            # update (``rbpf.draw_scan``), from every beam that hit, before lskip.
            margin = np.zeros(len(ranges))
            margin[hits] = graze_margins(ranges[hits], angles[hits], cfg)
            free_r = free_r - margin[keep]
        free_r = np.maximum(free_r, 0.0)
        stride = climb_stride(angles, every, cfg.climb_beam_spacing)
        rows = None
        if stride > 1:
            # Every stride-th beam of the scan's own order, so the subset does not
            # depend on which beams returned; when none of those returned, every beam.
            rows = np.flatnonzero((np.arange(len(ranges)) % (every * stride) == 0)[keep])
            if len(rows) == 0:
                rows = None
        return Beams(direction * r[:, None], direction * free_r[:, None], rows)

    def for_climb(self) -> Beams:
        """The beams the hill climbs score."""
        if self.climb_rows is None:
            return self
        return Beams(self.hit_xy[self.climb_rows],
                     None if self.free_xy is None else self.free_xy[self.climb_rows])


def climb_stride(angles: FloatArray, every: int, spacing_deg: float) -> int:
    """Of the beams kept (one in ``every`` of the scan's), the climbs score one in this
    many: the nearest whole number to ``spacing_deg`` over their angular spacing
    (median), at least 1."""
    if spacing_deg <= 0 or len(angles) < 2:
        return 1
    step = float(np.median(np.abs(np.diff(angles)))) * every
    if step <= 0:
        return 1
    return max(1, int(math.radians(spacing_deg) / step + 0.5))


@dataclass(frozen=True)
class KernelField:
    """Read-only view of the particles' kernel fields, scoring beams against them."""

    maps: ParticleMaps
    sigma: float
    lsigma: float
    # The free-cell test also in the hill climb's score (SlamConfig.climb_free_test).
    climb_free_test: bool = True
    # GMapping's per-offset free-cell test (SlamConfig.symmetric_free_test): a kernel
    # cell counts only if the free point's cell moved by its offset is not occupied.
    symmetric: bool = False

    @staticmethod
    def of(maps: ParticleMaps, cfg: SlamConfig) -> KernelField:
        return KernelField(maps, cfg.sigma, cfg.lsigma, cfg.climb_free_test,
                           cfg.symmetric_free_test)

    def without_free_test(self) -> KernelField:
        """The same field, its climb's score without the free-cell test."""
        return replace(self, climb_free_test=False)

    def with_symmetric_test(self) -> KernelField:
        """The same field, climbing and weighting with the symmetric free-cell test
        (the maps must keep the kernel mask)."""
        return replace(self, climb_free_test=True, symmetric=True)

    def for_refine(self, cfg: SlamConfig) -> KernelField:
        """The score of the second climb (``SlamConfig.unbiased_refine``): without the
        free-cell test, or with the symmetric one (``refine_symmetric``)."""
        return self.with_symmetric_test() if cfg.refine_symmetric else self.without_free_test()

    def mode(self, with_likelihood: bool, beams: Beams) -> int:
        """How the free points enter (``match_kernel.FREE_*``): in the climb's score
        only with ``climb_free_test``, in the likelihood always (when the beams have
        them)."""
        if beams.free_xy is None or not (with_likelihood or self.climb_free_test):
            return FREE_NONE
        if self.symmetric:
            return FREE_SYMMETRIC
        return FREE_SCORE if self.climb_free_test else FREE_LIKELIHOOD

    def arrays(self, mode: int) -> Maps:
        """The maps' flat arrays and constants the kernels read, in their order."""
        maps = self.maps
        g: GridGeometry = maps.geometry
        field = maps.nmask if mode == FREE_SYMMETRIC else maps.field
        ints = np.array([maps.tile_shift, maps.tile_mask, maps.tile_rows, maps.tile_cols,
                         maps.row_off, maps.col_off, maps.occupied_code], dtype=np.int64)
        floats = np.array([g.x0, g.y0, g.delta, self.sigma, self.lsigma, NULL_LIKELIHOOD])
        return (maps.table.reshape(-1), field.reshape(-1), maps.mean.reshape(-1),
                maps.offset_row, maps.offset_col, _BIT_LENGTH, ints, floats)

    def evaluate(self, particles: NDArray[np.int64], poses: FloatArray, beams: Beams,
                 with_likelihood: bool = False) -> tuple[FloatArray, FloatArray | None]:
        """Score (and optionally log-likelihood) of poses (P, C, 3) for each particle.

        ``d`` is the distance from the beam's (continuous) end point to the mean hit
        position of the nearest occupied cell of the kernel.
        """
        shape = poses.shape[:-1]
        rows = np.ascontiguousarray(poses.reshape(-1, 3), dtype=np.float64)
        owner = np.ascontiguousarray(np.broadcast_to(
            np.asarray(particles, dtype=np.int64).reshape((-1,) + (1,) * (len(shape) - 1)),
            shape).reshape(-1))
        mode = self.mode(with_likelihood, beams)
        score, ll = by_rows(evaluate_poses, rows, owner, *_points(self, beams, mode), mode,
                            with_likelihood, self.arrays(mode))
        return score.reshape(shape), ll.reshape(shape) if with_likelihood else None


def _points(field: KernelField, beams: Beams, mode: int) -> tuple[FloatArray, FloatArray]:
    """The end and free points as the kernels take them: in cells (no free points: a
    placeholder)."""
    d = field.maps.geometry.delta
    hit = np.ascontiguousarray(beams.hit_xy / d, dtype=np.float64)
    if mode == FREE_NONE or beams.free_xy is None:
        return hit, np.zeros((0, 2))
    return hit, np.ascontiguousarray(beams.free_xy / d, dtype=np.float64)


def optimize(field: KernelField, poses: FloatArray, beams: Beams, cfg: SlamConfig,
             particles: NDArray[np.int64] | None = None, fixed_beams: bool = False,
             ) -> tuple[FloatArray, FloatArray]:
    """Hill-climb poses (N, 3) of ``particles`` (default: all, in order).

    Returns (best poses, best scores). Each pose climbs on its own
    (``match_kernel.climb``), the particles in parallel. ``fixed_beams``: each climb
    scores only the beams that find an occupied cell at its start.
    """
    n = poses.shape[0]
    everyone = np.arange(n, dtype=np.int64) if particles is None else np.ascontiguousarray(
        particles, dtype=np.int64)
    beams = beams.for_climb()
    mode = field.mode(False, beams)
    return by_rows(climb, np.ascontiguousarray(poses, dtype=np.float64), everyone,
                   *_points(field, beams, mode), mode, float(cfg.lstep), float(cfg.astep),
                   int(cfg.iterations), fixed_beams, field.arrays(mode))


def _climb_both(field: KernelField, poses: FloatArray, second: FloatArray | None,
                beams: Beams, cfg: SlamConfig, every: NDArray[np.int64],
                ) -> tuple[FloatArray, FloatArray]:
    """Each pose's climb, and with ``second`` also a climb from that pose, the
    higher-scoring of the two kept: (poses, scores)."""
    if second is None:
        return optimize(field, poses, beams, cfg, every)
    n = len(poses)
    # Both starts of every pose climb in one batch (rows n.. are the second starts, in
    # the same particles' maps).
    both, both_score = optimize(field, np.concatenate([poses, second]), beams, cfg,
                                np.concatenate([every, every]))
    better = both_score[n:] > both_score[:n]
    return (np.where(better[:, None], both[n:], both[:n]),
            np.where(better, both_score[n:], both_score[:n]))


def match(field: KernelField, poses: FloatArray, beams: Beams, cfg: SlamConfig,
          second: FloatArray | None = None, particles: NDArray[np.int64] | None = None,
          ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """The filter's scan match of poses (N, 3) of ``particles`` (default: all, in order):
    (matched poses, their scores, the poses to weight them at; None: the matched poses).

    GMapping weights a particle by the likelihood at the pose its climb found, so
    the climb should maximise what the weight is judged by, the free-cell test
    included. With ``unbiased_refine`` (and the test in the climb) the weight is
    judged there, and a second climb, without the test (``KernelField.for_refine``),
    gives the pose: the test pulls every climb back (module docstring). With
    ``refine_from_start`` (the default) the second climb starts where the first did,
    with its steps, on every beam: it never sees the pose the test pulled back. Without
    it, from the first climb's end (the steps of ``SlamConfig.refine_steps``, only the
    beams found at its start with ``refine_fixed_beams``): a score flat within a cell
    left that pose about 2.5 cm behind on the loop logs (docs/results/slam-start-round.md).

    ``second`` (``climb_from_odometry``): each pose's climb starts from this pose as
    well, and the higher-scoring of the two matches goes on. The motion model's draw
    is what keeps the particles diverse, but GMapping's noise puts it 0.1 m and 0.2 rad
    per metre from the odometry, often outside the one-cell kernel's capture range;
    the odometry's own prediction is usually inside it.
    """
    n = len(poses)
    every = (np.arange(n, dtype=np.int64) if particles is None
             else np.ascontiguousarray(particles, dtype=np.int64))
    matched, score = _climb_both(field, poses, second, beams, cfg, every)
    if not (field.climb_free_test and cfg.unbiased_refine):
        return matched, score, None
    if cfg.refine_from_start:
        refined, _ = _climb_both(field.for_refine(cfg), poses, second, beams, cfg, every)
    else:
        refined, _ = optimize(field.for_refine(cfg), matched, beams, cfg.refine_steps(),
                              every, fixed_beams=cfg.refine_fixed_beams)
    return refined, score, matched


def likelihood(field: KernelField, poses: FloatArray, beams: Beams) -> tuple[FloatArray,
                                                                           FloatArray]:
    """(score, log-likelihood) of each particle's pose (N, 3) in its own map."""
    everyone = np.arange(poses.shape[0], dtype=np.int64)
    score, ll = field.evaluate(everyone, poses[:, None, :], beams, with_likelihood=True)
    assert ll is not None
    return score[:, 0], ll[:, 0]


def fuse_motion_prior(field: KernelField, matched: FloatArray, predicted: FloatArray,
                      prior_std: FloatArray, beams: Beams, step: float) -> FloatArray:
    """Translation of each matched pose (N, 3) fused with its motion prior.

    The scan's log-likelihood (without the free-cell test) is read at the match and
    ``+-step`` along the matched pose's own forward and lateral axes and fitted by a
    parabola along each: where it curves down it is a Gaussian of precision ``h``
    about its vertex (kept within ``step`` of the match). The fused offset along each
    axis is the precision-weighted mean of that vertex and of the motion prior's mean
    ``predicted`` (the pose odometry alone predicts, standard deviation ``prior_std``
    (N, 2) along the same axes): the mode of the product of the two, GMapping's
    Gaussian proposal (Grisetti et al. 2007) reduced to the two axes. Along an axis
    the scan leaves flat (a corridor longer than the scanner's range) the odometry
    decides; along one it pins down, the scan (the parabola's vertex, which on the
    one-cell kernel's stepped likelihood can lie up to a cell from the climb's
    maximum: measured, the vertex gave lower errors on the simulated loop logs than
    the climb's own maximum, docs/slam.md). The heading stays the match's.
    """
    n = matched.shape[0]
    th = matched[:, 2]
    axes = np.stack([np.stack([np.cos(th), np.sin(th)], 1),
                     np.stack([-np.sin(th), np.cos(th)], 1)], 1)  # (N, 2 axes, 2)
    stencil = np.repeat(matched[:, None, :], 5, axis=1)
    for k in range(2):
        stencil[:, 1 + 2 * k, :2] += step * axes[:, k]
        stencil[:, 2 + 2 * k, :2] -= step * axes[:, k]
    everyone = np.arange(n, dtype=np.int64)
    # Beams without free points: the likelihood without the free-cell test.
    _, ll = field.evaluate(everyone, stencil, Beams(beams.hit_xy), with_likelihood=True)
    assert ll is not None
    centre, plus, minus = ll[:, 0:1], ll[:, 1::2], ll[:, 2::2]
    # (N, 2) precision along each axis; none where the scan does not curve down.
    h = np.maximum((2.0 * centre - plus - minus) / (step * step), 0.0)
    vertex = np.clip(np.divide((plus - minus) / (2.0 * step), h, out=np.zeros_like(h),
                               where=h > 0), -step, step)
    toward = np.einsum("nkj,nj->nk", axes, predicted[:, :2] - matched[:, :2])
    prior_prec = 1.0 / np.maximum(prior_std, 1e-9) ** 2
    offset = (h * vertex + prior_prec * toward) / (h + prior_prec)
    out = matched.copy()
    out[:, :2] += np.einsum("nk,nkj->nj", offset, axes)
    return out


def _across(a: FloatArray, c: FloatArray, tolerance: float, *points: FloatArray,
            min_length: float = 0.0) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Unit normals of the lines through points ``a`` and ``c`` (K, 2), and whether
    every one of ``points`` (each (K, 2)) lies within ``tolerance`` of its line (and the
    line is longer than ``min_length``)."""
    t = c - a
    length = np.hypot(t[:, 0], t[:, 1])
    ok = length > max(min_length, 1e-9)
    safe = np.where(ok, length, 1.0)
    for b in points:
        ok &= np.abs(t[:, 0] * (b - a)[:, 1] - t[:, 1] * (b - a)[:, 0]) / safe <= tolerance
    return np.stack([-t[:, 1], t[:, 0]], axis=1) / safe[:, None], ok


def scan_normals(hit_xy: FloatArray, tolerance: float, span: int = 1,
                 min_length: float = 0.0) -> FloatArray:
    """Unit normal of the surface at each beam's end point (B, 2), in the sensor frame,
    from the scan itself: across the line through the end points ``span`` beams either
    side when every end point between lies within ``tolerance`` (m) of it, else the
    same with a shorter span, down to the two neighbours; else through the two on one
    side (the end of a wall before a gap or a corner: the wall it ends); (0, 0) where
    none fits (an isolated return, a scan of fewer than three) or, with ``min_length``
    (m), none that long does. The longer the line, the
    less the range noise tilts it: a tilted normal leaks the residual along a wall into
    the position along it (docs/results/slam-wide-normals.md)."""
    out = np.zeros_like(hit_xy)
    n = len(hit_xy)
    if n < 3:
        return out
    p = hit_xy
    found = np.zeros(n, dtype=bool)
    # Tried in this order, the first that fits wins: centred over the longest span that
    # fits, then from the left, then from the right.
    for k in range(min(span, (n - 1) // 2), 0, -1):
        between = [p[j:n - 2 * k + j] for j in range(1, 2 * k)]  # the ends within
        normal, ok = _across(p[:n - 2 * k], p[2 * k:], tolerance, *between,
                             min_length=min_length)
        take = ok & ~found[k:n - k]
        out[k:n - k][take] = normal[take]
        found[k:n - k] |= take
    normal, ok = _across(p[:-2], p[1:-1], tolerance, p[2:],  # b = i, line (i-2, i-1)
                         min_length=min_length)
    take = ok & ~found[2:]
    out[2:][take] = normal[take]
    found[2:] |= take
    normal, ok = _across(p[1:-1], p[2:], tolerance, p[:-2],  # b = i, line (i+1, i+2)
                         min_length=min_length)
    take = ok & ~found[:-2]
    out[:-2][take] = normal[take]
    return out


def graze_margins(r: FloatArray, a: FloatArray, cfg: SlamConfig) -> FloatArray:
    """Per beam (m) of beams that hit (ranges ``r``, angles ``a``, in scan order), how
    far before its end a beam stops clearing free space (``SlamConfig.graze_margin``).

    A beam that meets a straight surface at angle ``g`` runs within one cell of it for
    its last ``delta / tan(g)`` metres, so at a grazing angle it would clear the
    surface's own cells, which steeper beams mark occupied. The angle is the beam's to
    the surface normal from the scan's own end points (``scan_normals``, which gives
    the last beam of a wall before a corner or a gap the normal of the wall it ends); a
    beam without a normal (an isolated return) clears to its end as before. The margin
    is at most the beam's length. The free-cell test's point (``Beams.free_xy``) moves
    back by the same margin: the cell it tests is then one the beam has cleared, not
    one of the surface's own."""
    pts = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    normals = scan_normals(pts, cfg.line_tolerance, cfg.line_normal_span)
    # |cos| of the angle between the beam and the normal: the sine of the grazing angle
    facing = np.abs(np.cos(a) * normals[:, 0] + np.sin(a) * normals[:, 1])
    has = facing > 0
    cot = np.sqrt(np.maximum(1.0 - facing ** 2, 0.0)) / np.where(has, facing, 1.0)
    return np.where(has, np.minimum(cfg.graze_margin * cfg.delta * cot, r), 0.0)


def refine_lines(field: KernelField, poses: FloatArray, beams: Beams, cfg: SlamConfig,
                 particles: NDArray[np.int64] | None = None) -> tuple[FloatArray, FloatArray]:
    """Each pose (N, 3) of ``particles`` (default: all, in order) refined by Gauss-Newton
    against its map's surfaces (``SlamConfig.line_refine``): (refined poses, the scan's
    information about each (N, 3, 3), m and rad).

    The climbs score a beam by the distance to the nearest cell's mean hit position
    through a one-cell kernel: a score flat within a cell and, along a wall, rippled
    cell by cell, so a long wall pulls the pose along itself at random and the climb
    stops anywhere on a plateau (along a corridor: about 2-3 cm per update, behind the
    pose on average, docs/slam.md). Here a beam's residual is taken along the normal of
    the surface its end point lies on, from the scan itself (``scan_normals``): the
    side walls of a corridor then say nothing about the position along it, and what
    does (an end wall, a door's edge) is not drowned out. A beam without a normal (a
    corner, an isolated return) pulls in both axes with ``line_point_weight``.

    The information is ``J^T W J`` over the residuals' own weighted mean square (at
    least ``line_sigma_floor`` squared): the scan is trusted as well as it fits. (The
    likelihood's curvature, ``2 J^T W J / lsigma``, GMapping's inflated beam variance,
    let biased odometry pull a well-pinned match after it: docs/slam.md.)"""
    refined, info, _ = refine_lines_spread(field, poses, beams, cfg, particles)
    return refined, info


def refine_lines_spread(field: KernelField, poses: FloatArray, beams: Beams, cfg: SlamConfig,
                        particles: NDArray[np.int64] | None = None,
                        ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``refine_lines``, and (N,) the residual variance (m^2) its information assumes."""
    n = poses.shape[0]
    every = _rows_of(n, particles)
    hit, _ = _points(field, beams, FREE_NONE)
    normals = np.ascontiguousarray(scan_normals(beams.hit_xy, cfg.line_tolerance,
                                                 cfg.line_normal_span))
    out, spread = by_rows(_refine_lines_kernel, np.ascontiguousarray(poses, dtype=np.float64),
                          every, hit, normals, float(cfg.line_point_weight),
                          int(cfg.line_iterations), field.arrays(FREE_NONE))
    variance = np.maximum(spread, cfg.line_sigma_floor ** 2)
    return (np.ascontiguousarray(out[:, :3]), out[:, 3:].reshape(n, 3, 3) / variance[:, None, None],
            variance)


def _rows_of(n: int, particles: NDArray[np.int64] | None) -> NDArray[np.int64]:
    return np.arange(n, dtype=np.int64) if particles is None else np.ascontiguousarray(
        particles, dtype=np.int64)


def _translation_eigen(info: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eigenvalues (N, 2), ascending, and unit eigenvectors (N, 2, 2; column k is value
    k's) of the symmetrised translation block of each information (N, 3, 3)."""
    block = 0.5 * (info[:, :2, :2] + np.swapaxes(info[:, :2, :2], 1, 2))
    vals, vecs = np.linalg.eigh(block)
    return vals, vecs


def _prior_information(matched: FloatArray, prior_std: FloatArray) -> FloatArray:
    """(N, 2, 2) information of the motion prior, its standard deviations ``prior_std``
    (N, 2) along each matched pose's forward and lateral axes."""
    th = matched[:, 2]
    c, s = np.cos(th), np.sin(th)
    axes = np.stack([np.stack([c, s], 1), np.stack([-s, c], 1)], 1)  # (N, 2 axes, 2)
    prec = 1.0 / np.maximum(prior_std, 1e-9) ** 2
    return np.asarray(np.einsum("nki,nk,nkj->nij", axes, prec, axes), dtype=np.float64)


def drop_degenerate(info: FloatArray, ratio: float) -> FloatArray:
    """The translation block of each information (N, 3, 3) with its weaker eigenvalue
    set to 0 where it is below ``ratio`` times the stronger (N, 2, 2): along a direction
    the scan hardly constrains (a corridor's length) its information is not to be
    trusted (``SlamConfig.degenerate_ratio``)."""
    vals, vecs = _translation_eigen(info)
    weak = vals[:, 0] < ratio * vals[:, 1]
    vals = np.where(weak[:, None], np.stack([np.zeros(len(vals)), vals[:, 1]], 1), vals)
    return np.asarray(np.einsum("nik,nk,njk->nij", vecs, vals, vecs), dtype=np.float64)


def fuse_information(matched: FloatArray, info: FloatArray, predicted: FloatArray,
                     prior_std: FloatArray, degenerate_ratio: float = 0.0) -> FloatArray:
    """Translation of each matched pose (N, 3) fused with its motion prior: the mode of
    the product of the scan's Gaussian (mean ``matched``, information the translation
    block of ``info`` (N, 3, 3), at the matched heading) and the prior's (mean
    ``predicted``, standard deviations ``prior_std`` (N, 2) along the matched pose's own
    forward and lateral axes). Where the scan says nothing (a corridor's length) the
    odometry decides; the heading stays the match's. ``fuse_motion_prior`` with the
    information of ``refine_lines`` in place of the parabola fitted to the likelihood."""
    scan_info = (drop_degenerate(info, degenerate_ratio) if degenerate_ratio > 0
                 else info[:, :2, :2])
    return _product_mode(matched, scan_info, matched[:, :2],
                         _prior_information(matched, prior_std), predicted)


def _product_mode(poses: FloatArray, scan_info: FloatArray, scan_mean: FloatArray,
                  prior_info: FloatArray, predicted: FloatArray) -> FloatArray:
    """``poses`` (N, 3) with their translation the mode of the product of two Gaussians:
    the scan's (mean ``scan_mean`` (N, 2), information ``scan_info`` (N, 2, 2)) and the
    motion prior's (mean ``predicted``'s translation, information ``prior_info``)."""
    rhs = (np.einsum("nij,nj->ni", scan_info, scan_mean)
           + np.einsum("nij,nj->ni", prior_info, predicted[:, :2]))
    out = poses.copy()
    out[:, :2] = np.linalg.solve(scan_info + prior_info, rhs[..., None])[..., 0]
    return out


def degeneracy(info: FloatArray) -> float:
    """How well a scan match pins the position, from the refinement's information
    (N, 3, 3) of every particle: the smaller over the larger eigenvalue of the mean
    translational block. Near 1 the scan constrains every direction; near 0 it
    constrains one only (a long corridor: across, not along)."""
    block = np.asarray(info, dtype=np.float64)[:, :2, :2].mean(axis=0)
    low, high = np.linalg.eigvalsh(0.5 * (block + block.T))
    return float(max(low, 0.0) / high) if high > 0 else 0.0


#: ``weak_search``: a beam sees along the weak direction when its surface normal is
#: within 60 degrees of it, and that normal is taken across a line at least
#: ``WEAK_LINE`` times ``line_tolerance`` long (a shorter one, such as the two nearest
#: ends on a side wall at the scan's edge, is tilted by range noise by tens of
#: degrees); beams without a normal do not count (their residual along a side wall
#: is the offset to the cell's mean: the frontier's pull again).
#: The window spans the prior's ``WEAK_SPAN`` standard deviations along the direction
#: (and the refined pose), in ``WEAK_OFFSETS`` evenly spaced offsets.
WEAK_FACING = 0.5
WEAK_LINE = 2.0
WEAK_SPAN = 3.0
WEAK_OFFSETS = 81


def _contiguous(hit_xy: FloatArray, span: int) -> NDArray[np.bool_]:
    """(B,) whether the beams within ``span`` of each are neighbours in the scan, no
    beam left out between them (a beam out of range, a miss): a normal across such a
    gap joins two surfaces (the far ends of a corridor's two side walls, seen either
    side of the missing beams ahead, give a normal along the corridor)."""
    n = len(hit_xy)
    if n < 2:
        return np.ones(n, dtype=bool)
    angle = np.unwrap(np.arctan2(hit_xy[:, 1], hit_xy[:, 0]))
    step = np.diff(angle)
    gap = np.abs(step) > 1.5 * np.median(np.abs(step))
    # gaps[j] = gaps among the steps before beam j; a beam's window is steps i-span..i+span-1.
    gaps = np.concatenate([[0], np.cumsum(gap)])
    i = np.arange(n)
    lo, hi = np.clip(i - span, 0, n - 1), np.clip(i + span, 0, n - 1)
    return np.asarray(gaps[hi] - gaps[lo] == 0)


def weak_search(field: KernelField, refined: FloatArray, info: FloatArray,
                variance: FloatArray, predicted: FloatArray, prior_std: FloatArray,
                beams: Beams, cfg: SlamConfig, particles: NDArray[np.int64] | None = None,
                ) -> FloatArray:
    """The refinement's information along each particle's weakest direction replaced by
    a correlative search along it (``SlamConfig.weak_search``), then fused with the
    motion prior as ``fuse_information``: (N, 3) poses.

    Along a corridor the refinement's information comes mostly from the side walls'
    normals, tilted by range noise, and claims millimetres there; the climbs' pose it
    refines lies centimetres behind (the map's frontier). Here, along the weak
    eigenvector ``e`` of the refinement's translational information, the scan's cost is
    evaluated over a window (``match_kernel.weak_profile``) from the beams whose
    surfaces face ``e`` (an end wall, a door's edge) only, each the refinement's Cauchy
    loss of its residual, over the refinement's own residual variance; the window spans the
    prior's conditional Gaussian along ``e`` (3 standard deviations) and the refined
    pose. The product of that likelihood and the prior along ``e`` gives the mode
    (three-point parabola at the best offset) and, by its moments over the window, the
    variance: a likelihood flat over the window (no beam sees along ``e``) leaves the
    prior alone, a sharp one pins the pose. That 1-D result is turned back into the
    scan's Gaussian along ``e`` (the information and mean that, fused with the prior,
    give it), and the 2-D fusion with the prior follows."""
    n = refined.shape[0]
    vals, vecs = _translation_eigen(info)
    weak, strong = vecs[:, :, 0], vecs[:, :, 1]
    prior_info = _prior_information(refined, prior_std)
    p = np.einsum("ni,nij,nj->n", weak, prior_info, weak)
    t0 = np.einsum("ni,nij,nj->n", weak, prior_info, predicted[:, :2] - refined[:, :2]) / p
    sd = 1.0 / np.sqrt(p)
    lo = np.minimum(0.0, t0 - WEAK_SPAN * sd)
    hi = np.maximum(0.0, t0 + WEAK_SPAN * sd)
    grid = np.linspace(0.0, 1.0, WEAK_OFFSETS)
    offsets = lo[:, None] + (hi - lo)[:, None] * grid[None, :]  # (N, K)
    rows = np.ascontiguousarray(np.concatenate([refined, weak, offsets], axis=1))
    hit, _ = _points(field, beams, FREE_NONE)
    normals = scan_normals(beams.hit_xy, cfg.line_tolerance, cfg.line_normal_span,
                           min_length=WEAK_LINE * cfg.line_tolerance)
    normals = np.ascontiguousarray(np.where(
        _contiguous(beams.hit_xy, cfg.line_normal_span)[:, None], normals, 0.0))
    cost, _ = by_rows(weak_profile, rows, _rows_of(n, particles), hit, normals, WEAK_FACING,
                      field.arrays(FREE_NONE))
    d = field.maps.geometry.delta
    log_post = (-0.5 * cost * (d * d) / variance[:, None]
                - 0.5 * ((offsets - t0[:, None]) / sd[:, None]) ** 2)
    log_post -= log_post.max(axis=1, keepdims=True)
    w = np.exp(log_post)
    w /= w.sum(axis=1, keepdims=True)
    mean = (w * offsets).sum(axis=1)
    step = (hi - lo) / (WEAK_OFFSETS - 1)
    var = np.maximum((w * (offsets - mean[:, None]) ** 2).sum(axis=1), step * step / 12.0)
    # The mode, refined by a parabola through the best offset and its neighbours.
    best = np.clip(np.argmax(log_post, axis=1), 1, WEAK_OFFSETS - 2)
    at = np.arange(n)
    left, mid, right = log_post[at, best - 1], log_post[at, best], log_post[at, best + 1]
    curve = left - 2.0 * mid + right
    shift = np.where(curve < 0, 0.5 * (left - right) / np.where(curve < 0, curve, -1.0), 0.0)
    mode = offsets[at, best] + np.clip(shift, -1.0, 1.0) * step
    # The scan's Gaussian along the weak direction that, fused with the prior, gives
    # (mode, var): information lam, at offset mu.
    lam = np.maximum(1.0 / var - p, 0.0)
    mu = np.divide(mode * (lam + p) - p * t0, lam, out=np.zeros(n), where=lam > 0)
    scan_info = (np.einsum("ni,nj->nij", strong, strong) * vals[:, 1, None, None]
                 + np.einsum("ni,nj->nij", weak, weak) * lam[:, None, None])
    return _product_mode(refined, scan_info, refined[:, :2] + mu[:, None] * weak,
                         prior_info, predicted)
