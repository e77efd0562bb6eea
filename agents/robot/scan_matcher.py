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

Two variants, options measured but not the default (docs/slam.md, "Free-cell test
variants"): ``symmetric`` (``SlamConfig.symmetric_free_test``) tests as GMapping's score
loop does, per kernel offset: the cell at that offset from the end point must be
occupied and the free point's cell moved by the same offset not occupied; the nearest
passing cell counts. It reads a 3 x 3 occupancy mask per cell (``ParticleMaps.nmask``)
at the end and the free point, so it costs the same two gathers as the one-point test.
The two-stage climb (``SlamConfig.unbiased_refine``, ``rbpf.RBPF._climb``) climbs with
the one-point test, weights there, and climbs on without it for the pose.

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
are halved, up to ``iterations`` times. All particles climb in lock step; a
particle that has converged drops out of the batch.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from agents.robot.config import SlamConfig
from agents.robot.grid import MEAN_LEVELS, GridGeometry, ParticleMaps

FloatArray = NDArray[np.float64]
NULL_LIKELIHOOD = -0.5
FREE_CELL_RATIO = float(np.sqrt(2.0))

# Packed mean hit position (see grid.MEAN_LEVELS) -> position in the cell, in cells.
_PACKED = np.arange(65536)
_MEAN_X = ((_PACKED >> 8) + 0.5) / MEAN_LEVELS
_MEAN_Y = ((_PACKED & 0xFF) + 0.5) / MEAN_LEVELS

# Bit length of a 9-bit kernel mask (ParticleMaps.nmask): the code of its nearest cell.
_BIT_LENGTH = np.array([int(m).bit_length() for m in range(512)], dtype=np.uint8)

_MOVES = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)


@dataclass(frozen=True)
class Beams:
    """The beams of one scan used for matching, in the sensor frame."""

    hit_xy: FloatArray  # (B, 2) end points of beams shorter than the usable range
    # (B, 2) points sqrt(2) cells before the end: the likelihood's free-cell test
    free_xy: FloatArray | None = None

    @staticmethod
    def from_scan(ranges: FloatArray, angles: FloatArray, cfg: SlamConfig) -> Beams:
        keep = (ranges > 0) & (ranges < cfg.max_urange) & np.isfinite(ranges)
        if cfg.lskip > 0:
            skip = np.zeros_like(keep)
            skip[:: cfg.lskip + 1] = True
            keep &= skip
        r, a = ranges[keep], angles[keep]
        direction = np.stack([np.cos(a), np.sin(a)], axis=1)
        free_r = np.maximum(r - cfg.delta * FREE_CELL_RATIO, 0.0)
        return Beams(direction * r[:, None], direction * free_r[:, None])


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

    def rotate(self, theta: FloatArray, beams: Beams) -> Rotated:
        """The beams turned by headings ``theta`` (P, K), in cell units: (P, K, B) each."""
        d = self.maps.geometry.delta
        c, s = np.cos(theta)[..., None], np.sin(theta)[..., None]
        px, py = beams.hit_xy[:, 0] / d, beams.hit_xy[:, 1] / d
        return Rotated(c * px - s * py, s * px + c * py)

    def translation(self, poses: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Positions (..., 3) in cell units from the grid origin, shaped (..., 1)."""
        g = self.maps.geometry
        return ((poses[..., 0] - g.x0) / g.delta)[..., None], (
            (poses[..., 1] - g.y0) / g.delta)[..., None]

    def evaluate(self, particles: NDArray[np.int64], poses: FloatArray, beams: Beams,
                 with_likelihood: bool = False) -> tuple[FloatArray, FloatArray | None]:
        """Score (and optionally log-likelihood) of poses (P, C, 3) for each particle.

        ``d`` is the distance from the beam's (continuous) end point to the mean hit
        position of the nearest occupied cell of the kernel.
        """
        r = self.rotate(poses[..., 2], beams)
        tx, ty = self.translation(poses)
        free = None
        if (with_likelihood or self.climb_free_test) and beams.free_xy is not None:
            f = self.rotate(poses[..., 2], Beams(beams.free_xy))
            free = (f.hit_u + tx, f.hit_v + ty)
        return self.score_points(particles, r.hit_u + tx, r.hit_v + ty, with_likelihood, free)

    def score_points(self, particles: NDArray[np.int64], hit_u: FloatArray, hit_v: FloatArray,
                     with_likelihood: bool = False,
                     free: tuple[FloatArray, FloatArray] | None = None,
                     ) -> tuple[FloatArray, FloatArray | None]:
        """Score of beam end points (P, C, B) given in cell units (consumed in place)."""
        maps = self.maps
        g: GridGeometry = maps.geometry
        sh, mask = maps.tile_shift, maps.tile_mask
        tile_rows, tile_cols = maps.tile_rows, maps.tile_cols
        base = (particles.astype(np.int32) * tile_rows).reshape(
            (-1,) + (1,) * (hit_u.ndim - 1))
        table = maps.table.reshape(-1)
        symmetric = self.symmetric and free is not None
        field = (maps.nmask if symmetric else maps.field).reshape(-1)

        def lookup(u: FloatArray, v: FloatArray) -> tuple[
                FloatArray, FloatArray, NDArray[np.uint8] | NDArray[np.uint16],
                NDArray[np.int32], NDArray[np.int32], NDArray[np.int32], NDArray[np.int32]]:
            """Fractional position in the cell, field code (the kernel mask when
            symmetric), tile row/col, row/col in it."""
            cu, cv = np.floor(u), np.floor(v)
            # Tile-grid cell; a clipped tile position outside the map is the empty tile
            # (ParticleMaps keeps a ring of it), so no inside test is needed. int32 is
            # enough (ParticleMaps caps its pool below 2**31 cells) and halves the traffic.
            col = cu.astype(np.int32)
            col += maps.col_off
            row = cv.astype(np.int32)
            row += maps.row_off
            trow = np.clip(row >> sh, 0, tile_rows - 1)
            tcol = np.clip(col >> sh, 0, tile_cols - 1)
            row &= mask
            col &= mask
            key = base + trow
            key *= tile_cols
            key += tcol
            idx = np.take(table, key)
            idx <<= 2 * sh
            idx |= row << sh
            idx |= col
            code = np.take(field, idx)
            u -= cu
            v -= cv
            return u, v, code, trow, tcol, row, col

        fu, fv, code, trow, tcol, lrow, lcol = lookup(hit_u, hit_v)
        free_ok = None
        if symmetric:
            assert free is not None
            # Kernel cells occupied around the end point whose counterpart around the
            # free point is not occupied; the nearest of them.
            code = np.take(_BIT_LENGTH, code & ~lookup(free[0], free[1])[2])
        elif free is not None:
            free_ok = lookup(free[0], free[1])[2] != maps.occupied_code
            if self.climb_free_test:
                code *= free_ok  # the test in the score and the likelihood alike
        # np.take on 1-D tables: much cheaper than fancy indexing a (codes, 2) table.
        off_r = np.take(maps.offset_row, code)
        off_c = np.take(maps.offset_col, code)
        # The occupied cell's mean hit position. The field only names occupied cells of
        # the same particle inside the grid (possibly in the next tile: carry the local
        # row/col over), and code 0 reads offset (0, 0): the index is valid.
        lrow += off_r
        lcol += off_c
        trow += lrow >> sh
        tcol += lcol >> sh
        lrow &= mask
        lcol &= mask
        trow += base
        trow *= tile_cols
        trow += tcol
        idx = np.take(table, trow)
        idx <<= 2 * sh
        idx |= lrow << sh
        idx |= lcol
        packed = np.take(maps.mean.reshape(-1), idx)
        mx, my = np.take(_MEAN_X, packed), np.take(_MEAN_Y, packed)
        d2 = ((fu - mx - off_c) ** 2 + (fv - my - off_r) ** 2) * (g.delta * g.delta)
        # Multiplying by the mask equals np.where(found, x, 0) here (x is finite) and is
        # several times cheaper.
        found = code > 0
        score = (np.exp(-d2 / self.sigma) * found).sum(axis=-1)
        if not with_likelihood:
            return score, None
        if free_ok is not None and not self.climb_free_test:
            found &= free_ok
        ll = ((-d2 / self.lsigma) * found + (~found) * (NULL_LIKELIHOOD / self.lsigma)).sum(
            axis=-1)
        return score, ll


@dataclass
class Rotated:
    """Beam end points turned by some headings, in cells."""

    hit_u: FloatArray
    hit_v: FloatArray

    def take(self, rows: NDArray[np.int64]) -> Rotated:
        return Rotated(self.hit_u[rows], self.hit_v[rows])


def _candidate_points(same: Rotated, turned: Rotated, tx: FloatArray, ty: FloatArray,
                      ) -> tuple[FloatArray, FloatArray]:
    """End points of the six moves: the four shifts keep the heading (``same``)."""
    out = []
    for a, b, t in ((same.hit_u, turned.hit_u, tx), (same.hit_v, turned.hit_v, ty)):
        pts = np.empty((a.shape[0], 6, a.shape[2]))
        np.add(a, t[:, :4], out=pts[:, :4])
        np.add(b, t[:, 4:], out=pts[:, 4:])
        out.append(pts)
    return out[0], out[1]


def optimize(field: KernelField, poses: FloatArray, beams: Beams, cfg: SlamConfig,
             particles: NDArray[np.int64] | None = None) -> tuple[FloatArray, FloatArray]:
    """Hill-climb poses (N, 3) of ``particles`` (default: all, in order).

    Returns (best poses, best scores). The four shift moves keep a particle's heading,
    so the beams turned by the current heading are kept between iterations and only
    the two turn moves are rotated anew (the same arithmetic as ``evaluate``).
    """
    n = poses.shape[0]
    everyone = np.arange(n, dtype=np.int64) if particles is None else particles
    current = poses.copy()
    rot = field.rotate(current[:, None, 2], beams)
    tx, ty = field.translation(current[:, None, :])
    # With the free-cell test in the score the free points climb along (same moves).
    free_beams = Beams(beams.free_xy) if (
        field.climb_free_test and beams.free_xy is not None) else None
    rot_free = None if free_beams is None else field.rotate(current[:, None, 2], free_beams)
    current_score, _ = field.score_points(
        everyone, rot.hit_u + tx, rot.hit_v + ty,
        free=None if rot_free is None else (rot_free.hit_u + tx, rot_free.hit_v + ty))
    current_score = current_score[:, 0]
    best_score = np.full(n, -np.inf)
    ldelta = np.full(n, cfg.lstep)
    adelta = np.full(n, cfg.astep)
    refinement = np.zeros(n, dtype=np.int64)
    active = np.ones(n, dtype=bool)
    while active.any():
        a = np.flatnonzero(active)
        stalled = best_score[a] >= current_score[a]
        refinement[a[stalled]] += 1
        ldelta[a[stalled]] *= 0.5
        adelta[a[stalled]] *= 0.5
        best_score[a] = current_score[a]
        step = np.stack([ldelta[a], ldelta[a], adelta[a]], axis=1)
        candidates = current[a][:, None, :] + _MOVES[None, :, :] * step[:, None, :]
        turned = field.rotate(candidates[:, 4:, 2], beams)
        tx, ty = field.translation(candidates)
        turned_free = None
        free = None
        if free_beams is not None and rot_free is not None:
            turned_free = field.rotate(candidates[:, 4:, 2], free_beams)
            free = _candidate_points(rot_free.take(a), turned_free, tx, ty)
        scores, _ = field.score_points(everyone[a], *_candidate_points(
            rot.take(a), turned, tx, ty), free=free)
        pick = np.argmax(scores, axis=1)
        top = scores[np.arange(len(a)), pick]
        better = top > current_score[a]
        current[a[better]] = candidates[np.flatnonzero(better), pick[better]]
        current_score[a[better]] = top[better]
        # A particle that took a turn move now has that move's rotated beams.
        took = np.flatnonzero(better & (pick >= 4))
        if len(took):
            src = turned.take(took)
            k = pick[took] - 4
            for name in ("hit_u", "hit_v"):
                getattr(rot, name)[a[took], 0] = getattr(src, name)[np.arange(len(took)), k]
            if rot_free is not None and turned_free is not None:
                src = turned_free.take(took)
                for name in ("hit_u", "hit_v"):
                    getattr(rot_free, name)[a[took], 0] = getattr(src, name)[
                        np.arange(len(took)), k]
        active[a] = (current_score[a] > best_score[a]) | (refinement[a] < cfg.iterations)
    current[:, 2] = (current[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return current, current_score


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
