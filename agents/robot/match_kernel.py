"""Compiled inner loops of the scan matcher (numba): the score of a pose and the climb.

The scan matcher's hot path is a gather per beam, per candidate pose, per particle,
into the particles' tiled maps (``grid.ParticleMaps``): a chain of about forty numpy
operations on (particles, 6 moves, beams) arrays per climb step, every one a pass
over memory. Here the same arithmetic runs one beam at a time in compiled code, and
each particle's climb runs on its own (no lock step, no temporaries), particles in
parallel over the cores (each one's climb depends on nothing but its own map, so the
result does not depend on the number of threads).

What is computed is described in ``scan_matcher``; this module only evaluates it,
operation for operation as described there (only the order of the sum over beams,
and the exponential's last bit, may differ from a numpy evaluation of the same
formulas). The kernels release the GIL; ``by_rows`` runs one on interleaved shares
of the rows on ``kernel_threads``' pool, one thread per core.

Free-cell test modes (``FREE_*``): how the point ``sqrt(2)`` cells before a beam's
end enters. ``FREE_NONE``: not at all. ``FREE_SCORE``: a beam whose free point is in
an occupied cell finds nothing (score and likelihood). ``FREE_LIKELIHOOD``: only the
likelihood applies that test. ``FREE_SYMMETRIC``: GMapping's per-offset test (the
kernel masks of the end and the free point, ``ParticleMaps.nmask``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from agents.robot.kernel_threads import threads, workers
from agents.robot.particle_maps import MEAN_LEVELS

#: Exact: MEAN_LEVELS is a power of two.
assert MEAN_LEVELS & (MEAN_LEVELS - 1) == 0
_INV_LEVELS = 1.0 / MEAN_LEVELS
FREE_NONE = 0
FREE_SCORE = 1
FREE_LIKELIHOOD = 2
FREE_SYMMETRIC = 3

FloatArray = NDArray[np.float64]
#: The maps as the kernels read them (``scan_matcher.KernelField.arrays``): flat tile
#: table, flat field (or kernel masks), flat packed means, the offset of each code
#: (rows, cols), the code of each kernel mask, and the constants ``ints`` (tile shift,
#: tile mask, tile rows, tile cols, row offset, col offset, occupied code) and
#: ``floats`` (x0, y0, cell size, sigma, lsigma, null likelihood).
Maps = tuple[NDArray[np.int32], NDArray[np.generic], NDArray[np.uint16], NDArray[np.int32],
             NDArray[np.int32], NDArray[np.uint8], NDArray[np.int64], FloatArray]


@njit(cache=True, nogil=True)
def _code_at(u: float, v: float, base: int, field: NDArray[np.generic],
             table: NDArray[np.int32], ints: NDArray[np.int64]) -> tuple[int, int, int, int,
                                                                        int, float, float]:
    """Field code at point (u, v) (cells) of the particle whose table rows start at
    ``base``: (code, tile row, tile col, row and col in the tile, fraction u, v)."""
    sh, mask, tile_rows, tile_cols = ints[0], ints[1], ints[2], ints[3]
    cu, cv = math.floor(u), math.floor(v)
    col = cu + ints[5]
    row = cv + ints[4]
    # A clipped tile position outside the map is the empty tile (ParticleMaps keeps
    # a ring of it): no inside test is needed.
    trow = min(max(row >> sh, 0), tile_rows - 1)
    tcol = min(max(col >> sh, 0), tile_cols - 1)
    row &= mask
    col &= mask
    tile = int(table[(base + trow) * tile_cols + tcol])
    code = int(field[(tile << (2 * sh)) | (row << sh) | col])
    return code, trow, tcol, row, col, u - cu, v - cv


@njit(cache=True, nogil=True)
def _matched_mean(code: int, trow: int, tcol: int, lrow: int, lcol: int, base: int,
                  maps: Maps) -> tuple[float, float, int, int]:
    """The mean hit position of the occupied cell that field code ``code`` names from
    the cell (``_code_at``'s tile row and col, row and col in the tile): (col and row
    within that cell, 0..1; its col and row offset from the first cell). The field
    only names occupied cells of the same particle inside the grid, possibly in the
    next tile: carry over."""
    table, _, mean, offset_row, offset_col, _, ints, _ = maps
    sh, mask, tile_cols = ints[0], ints[1], ints[3]
    off_r, off_c = int(offset_row[code]), int(offset_col[code])
    lrow += off_r
    lcol += off_c
    trow += lrow >> sh
    tcol += lcol >> sh
    lrow &= mask
    lcol &= mask
    tile = int(table[(base + trow) * tile_cols + tcol])
    packed = int(mean[(tile << (2 * sh)) | (lrow << sh) | lcol])
    return ((packed >> 8) + 0.5) * _INV_LEVELS, ((packed & 0xFF) + 0.5) * _INV_LEVELS, off_c, off_r


@njit(cache=True, nogil=True)
def _score(hu: FloatArray, hv: FloatArray, qu: FloatArray, qv: FloatArray, tx: float,
           ty: float, particle: int, mode: int, want_ll: bool, maps: Maps,
           use: NDArray[np.uint8], record: bool) -> tuple[float, float]:
    """(score, log-likelihood) of beams already turned to the pose's heading (``hu``,
    ``hv``; free points ``qu``, ``qv``; cells) and moved by (``tx``, ``ty``) cells.

    ``use`` (B, or empty: every beam): with ``record``, set to which beams find an
    occupied cell here; without, only those beams are scored."""
    table, field, _, _, _, bit_length, ints, floats = maps
    tile_rows, occupied = ints[2], ints[6]
    d, sigma, lsigma, null = floats[2], floats[3], floats[4], floats[5]
    base = particle * tile_rows
    score = 0.0
    ll = 0.0
    restrict = use.shape[0] > 0 and not record
    for b in range(hu.shape[0]):
        if restrict and use[b] == 0:
            continue
        code, trow, tcol, lrow, lcol, fu, fv = _code_at(hu[b] + tx, hv[b] + ty, base, field,
                                                        table, ints)
        free_ok = True
        # An end that finds nothing scores nothing in every mode (the symmetric test
        # only clears bits of ``code``): its free point need not be looked up.
        if mode != FREE_NONE and code != 0:
            fcode = _code_at(qu[b] + tx, qv[b] + ty, base, field, table, ints)[0]
            if mode == FREE_SYMMETRIC:
                code = int(bit_length[code & ~fcode & 0x1FF])
            else:
                free_ok = fcode != occupied
                if mode == FREE_SCORE and not free_ok:
                    code = 0
        if record and use.shape[0] > 0:
            use[b] = code > 0
        if code == 0:
            if want_ll:
                ll += null / lsigma
            continue
        mu, mv, off_c, off_r = _matched_mean(code, trow, tcol, lrow, lcol, base, maps)
        ex = fu - mu - off_c
        ey = fv - mv - off_r
        d2 = (ex * ex + ey * ey) * (d * d)
        score += math.exp(-d2 / sigma)
        if want_ll:
            if mode == FREE_LIKELIHOOD and not free_ok:
                ll += null / lsigma
            else:
                ll += -d2 / lsigma
    return score, ll


@njit(cache=True, nogil=True)
def _turn(th: float, pu: FloatArray, pv: FloatArray, ou: FloatArray, ov: FloatArray) -> None:
    """``(ou, ov)`` = points ``(pu, pv)`` turned by ``th``."""
    c, s = math.cos(th), math.sin(th)
    for b in range(pu.shape[0]):
        ou[b] = c * pu[b] - s * pv[b]
        ov[b] = s * pu[b] + c * pv[b]


@njit(cache=True, nogil=True)
def _shift(x: float, y: float, floats: FloatArray) -> tuple[float, float]:
    """World position -> cells from the grid's corner."""
    return (x - floats[0]) / floats[2], (y - floats[1]) / floats[2]


@njit(cache=True, nogil=True)
def _move(x: float, y: float, th: float, k: int, ldelta: float, adelta: float,
          ) -> tuple[float, float, float]:
    """The pose after move ``k`` of the climb: +x, -x, +y, -y, +theta, -theta."""
    if k == 0:
        return x + ldelta, y, th
    if k == 1:
        return x - ldelta, y, th
    if k == 2:
        return x, y + ldelta, th
    if k == 3:
        return x, y - ldelta, th
    if k == 4:
        return x, y, th + adelta
    return x, y, th - adelta


@njit(cache=True, nogil=True)
def evaluate_poses(poses: FloatArray, particles: NDArray[np.int64], hit: FloatArray,
                   free: FloatArray, mode: int, want_ll: bool, maps: Maps,
                   ) -> tuple[FloatArray, FloatArray]:
    """Score and log-likelihood of poses (R, 3), row ``r`` in map ``particles[r]``;
    ``hit``/``free`` (B, 2) beam end and free points in the sensor frame, in cells."""
    n, nb = poses.shape[0], hit.shape[0]
    nf = free.shape[0]
    score = np.empty(n)
    ll = np.empty(n)
    for r in range(n):
        hu, hv = np.empty(nb), np.empty(nb)
        qu, qv = np.empty(nf), np.empty(nf)
        _turn(poses[r, 2], hit[:, 0], hit[:, 1], hu, hv)
        _turn(poses[r, 2], free[:, 0], free[:, 1], qu, qv)
        tx, ty = _shift(poses[r, 0], poses[r, 1], maps[7])
        score[r], ll[r] = _score(hu, hv, qu, qv, tx, ty, particles[r], mode, want_ll, maps,
                                 np.empty(0, dtype=np.uint8), False)
    return score, ll


@njit(cache=True, nogil=True)
def climb(poses: FloatArray, particles: NDArray[np.int64], hit: FloatArray, free: FloatArray,
          mode: int, lstep: float, astep: float, iterations: int, fixed: bool, maps: Maps,
          ) -> tuple[FloatArray, FloatArray]:
    """GMapping's hill climb of every row of ``poses`` (R, 3) in map ``particles[r]``.

    Per row: try the six moves +-lstep in x, y and +-astep in theta; take the best
    if it beats the current score (the first of equals, in the order +x, -x, +y, -y,
    +theta, -theta; the move back to the pose just left is not scored: it scored
    lower); when none does, halve the steps, up to ``iterations`` times; stop
    when a halving has not helped after the last one. The four shifts keep the
    heading, so the beams turned to the current heading are kept until a turn is
    taken. ``fixed``: only the beams that find an occupied cell at the start pose are
    scored, all along the climb. Returns (poses with wrapped headings, scores).
    """
    n, nb, nf = poses.shape[0], hit.shape[0], free.shape[0]
    floats = maps[7]
    out = poses.copy()
    out_score = np.empty(n)
    for r in range(n):
        p = particles[r]
        # Beams at the current heading, and at the two turned candidates.
        hu, hv, qu, qv = np.empty(nb), np.empty(nb), np.empty(nf), np.empty(nf)
        turned = np.empty((2, 4, max(nb, nf)))
        cx, cy, ct = poses[r, 0], poses[r, 1], poses[r, 2]
        _turn(ct, hit[:, 0], hit[:, 1], hu, hv)
        _turn(ct, free[:, 0], free[:, 1], qu, qv)
        tx, ty = _shift(cx, cy, floats)
        use = np.ones(nb if fixed else 0, dtype=np.uint8)
        # With ``fixed`` the start's score records the beams found there (those not
        # found add nothing, so it is the restricted score too).
        current = _score(hu, hv, qu, qv, tx, ty, p, mode, False, maps, use, fixed)[0]
        best = -np.inf
        ldelta, adelta = lstep, astep
        refinement = 0
        back = -1
        while True:
            if best >= current:
                refinement += 1
                ldelta *= 0.5
                adelta *= 0.5
            best = current
            top = -np.inf
            pick = -1
            for k in range(6):
                if k == back:
                    continue
                mx, my, mt = _move(cx, cy, ct, k, ldelta, adelta)
                sx, sy = _shift(mx, my, floats)
                if k < 4:
                    sc = _score(hu, hv, qu, qv, sx, sy, p, mode, False, maps, use, False)[0]
                else:
                    t = turned[k - 4]
                    _turn(mt, hit[:, 0], hit[:, 1], t[0, :nb], t[1, :nb])
                    _turn(mt, free[:, 0], free[:, 1], t[2, :nf], t[3, :nf])
                    sc = _score(t[0, :nb], t[1, :nb], t[2, :nf], t[3, :nf], sx, sy, p, mode,
                                False, maps, use, False)[0]
                if sc > top:
                    top, pick = sc, k
            # The move opposite the one just taken, at the same step, returns to the
            # pose left, which scored below this one: it cannot win, and is not scored.
            back = -1
            if top > current:
                current = top
                back = pick ^ 1
                cx, cy, ct = _move(cx, cy, ct, pick, ldelta, adelta)
                if pick >= 4:
                    t = turned[pick - 4]
                    for b in range(nb):  # (a loop: slice assignment compiles slowly)
                        hu[b], hv[b] = t[0, b], t[1, b]
                    for b in range(nf):
                        qu[b], qv[b] = t[2, b], t[3, b]
            if not (current > best or refinement < iterations):
                break
        out[r, 0], out[r, 1] = cx, cy
        out[r, 2] = (ct + np.pi) % (2 * np.pi) - np.pi
        out_score[r] = current
    return out, out_score


#: Fewer rows than this per thread are not worth a hand-over.
MIN_ROWS_PER_THREAD = 8


def by_rows(kernel: Callable[..., tuple[FloatArray, FloatArray]], poses: FloatArray,
            particles: NDArray[np.int64], *args: Any) -> tuple[FloatArray, FloatArray]:
    """``kernel(poses, particles, *args)`` (rows independent, two arrays out by row),
    the rows shared out among ``threads()`` threads; the same result as one call."""
    n = poses.shape[0]
    k = min(threads(), n // MIN_ROWS_PER_THREAD)
    if k <= 1:
        return kernel(poses, particles, *args)
    pool = workers(k)
    shares = [np.arange(i, n, k) for i in range(k)]
    jobs = [pool.submit(kernel, np.ascontiguousarray(poses[rows]), particles[rows], *args)
            for rows in shares]
    parts = [job.result() for job in jobs]
    out_a = np.empty((n, *parts[0][0].shape[1:]))
    out_b = np.empty(n)
    for rows, (a, b) in zip(shares, parts, strict=True):
        out_a[rows], out_b[rows] = a, b
    return out_a, out_b


#: Residuals (cells) of the line refinement: left out beyond ``_REACH``, weighted by
#: Cauchy with scale ``_CAUCHY`` below it.
_REACH = 1.0
_CAUCHY = 0.5


@njit(cache=True, nogil=True)
def refine_lines(poses: FloatArray, particles: NDArray[np.int64], hit: FloatArray,
                 normals: FloatArray, point_weight: float, iterations: int, maps: Maps,
                 ) -> tuple[FloatArray, FloatArray]:
    """Gauss-Newton refinement of every row of ``poses`` (R, 3) in map ``particles[r]``
    (``scan_matcher.refine_lines``): each beam whose end finds an occupied cell in the
    kernel pulls it toward that cell's mean hit position along the beam's surface
    normal (``normals`` (B, 2), sensor frame: point to line), or, for a beam without
    one ((0, 0)), in both axes with weight ``point_weight`` (point to point). A
    residual beyond a cell is left out, the rest weighted by Cauchy (half a cell).
    Each step solves the 3 x 3 normal equations with Marquardt's damping (and a floor
    of a millionth of the largest diagonal term: a direction no beam constrains does
    not move), at most half a cell and 0.01 rad. Returns (R, 12): the pose after
    ``iterations`` steps and ``J^T W J`` there (row-major 3 x 3, m and rad: the
    information per unit residual variance), and (R,) the weighted mean squared
    residual there (m^2; inf when no beam counted)."""
    n, nb = poses.shape[0], hit.shape[0]
    floats, ints = maps[7], maps[6]
    d = floats[2]
    out = np.zeros((n, 12))
    spread = np.full(n, np.inf)
    hu, hv = np.empty(nb), np.empty(nb)
    h = np.zeros((3, 3))
    g = np.zeros(3)
    for r in range(n):
        base = particles[r] * ints[2]
        cx, cy = _shift(poses[r, 0], poses[r, 1], floats)
        ct = poses[r, 2]
        for it in range(iterations + 1):
            _turn(ct, hit[:, 0], hit[:, 1], hu, hv)
            c, s = math.cos(ct), math.sin(ct)
            h[:, :] = 0.0
            g[:] = 0.0
            count = 0
            sw = swr = 0.0
            for b in range(nb):
                eu, ev = hu[b] + cx, hv[b] + cy
                code, trow, tcol, lrow, lcol, _, _ = _code_at(eu, ev, base, maps[1], maps[0],
                                                              ints)
                if code == 0:
                    continue
                fu, fv, off_c, off_r = _matched_mean(code, trow, tcol, lrow, lcol, base, maps)
                ru = eu - ((math.floor(eu) + off_c) + fu)
                rv = ev - ((math.floor(ev) + off_r) + fv)
                # The end moves by (1, 0), (0, 1) and, per radian, (-hv, hu).
                su, sv = normals[b, 0], normals[b, 1]
                if su != 0.0 or sv != 0.0:
                    nu, nv = c * su - s * sv, s * su + c * sv
                    res = nu * ru + nv * rv
                    if abs(res) > _REACH:
                        continue
                    w = 1.0 / (1.0 + (res / _CAUCHY) ** 2)
                    j2 = -nu * hv[b] + nv * hu[b]
                    h[0, 0] += w * nu * nu
                    h[0, 1] += w * nu * nv
                    h[0, 2] += w * nu * j2
                    h[1, 1] += w * nv * nv
                    h[1, 2] += w * nv * j2
                    h[2, 2] += w * j2 * j2
                    g[0] += w * nu * res
                    g[1] += w * nv * res
                    g[2] += w * j2 * res
                    sw += w
                    swr += w * res * res
                else:
                    dist2 = ru * ru + rv * rv
                    if point_weight <= 0.0 or dist2 > _REACH * _REACH:
                        continue
                    w = point_weight / (1.0 + dist2 / (_CAUCHY * _CAUCHY))
                    h[0, 0] += w
                    h[1, 1] += w
                    h[0, 2] -= w * hv[b]
                    h[1, 2] += w * hu[b]
                    h[2, 2] += w * (hu[b] * hu[b] + hv[b] * hv[b])
                    g[0] += w * ru
                    g[1] += w * rv
                    g[2] += w * (hu[b] * rv - hv[b] * ru)
                    sw += 2.0 * w
                    swr += w * dist2
                count += 1
            h[1, 0], h[2, 0], h[2, 1] = h[0, 1], h[0, 2], h[1, 2]
            spread[r] = swr / sw * d * d if sw > 0.0 else np.inf
            if it == iterations or count < 3:
                break
            a = h.copy()
            floor = 1e-6 * max(h[0, 0], h[1, 1], h[2, 2]) + 1e-12
            for i in range(3):
                a[i, i] += 1e-3 * h[i, i] + floor
            step = np.linalg.solve(a, -g)
            cx += min(max(step[0], -0.5), 0.5)
            cy += min(max(step[1], -0.5), 0.5)
            ct += min(max(step[2], -0.01), 0.01)
        out[r, 0] = floats[0] + cx * d
        out[r, 1] = floats[1] + cy * d
        out[r, 2] = (ct + np.pi) % (2 * np.pi) - np.pi
        # In m and rad: a residual of r cells is r * d m, a shift of u cells u * d m,
        # so the translation block keeps its value; the heading's lever arms are cells.
        for i in range(3):
            for j in range(3):
                out[r, 3 + 3 * i + j] = h[i, j] * (d if i == 2 else 1.0) * (d if j == 2 else 1.0)
    return out, spread


@njit(cache=True, nogil=True)
def weak_profile(rows: FloatArray, particles: NDArray[np.int64], hit: FloatArray,
                 normals: FloatArray, facing: float, maps: Maps,
                 ) -> tuple[FloatArray, FloatArray]:
    """The scan's robust cost along one direction of every row of ``rows`` (R, 5 + K:
    a pose, a unit axis in the world frame, K offsets along it in m; one row per
    particle so that ``by_rows`` can share them out) in map ``particles[r]``
    (``scan_matcher.weak_search``): at each offset along the axis, the sum over the
    beams that see along the axis of the Cauchy loss ``c**2 log(1 + (res / c)**2)``
    (cells squared; ``c`` = ``_CAUCHY``, as ``refine_lines`` weights its residuals),
    ``res`` the residual of ``refine_lines`` (from the end point to the matched cell's
    mean hit position, along the beam's normal) capped at ``_REACH``, a beam that finds
    no occupied cell costing the cap.
    A beam sees along the axis when its normal (``normals`` (B, 2), sensor frame;
    (0, 0): none), turned to the world, is within ``acos(facing)`` of it: an end wall,
    a door's edge, not a corridor's side walls, whose normals only tilt with range
    noise. Returns (R, K) costs and (R,) the number of beams counted."""
    n, nb, k = rows.shape[0], hit.shape[0], rows.shape[1] - 5
    floats, ints = maps[7], maps[6]
    d = floats[2]
    cost = np.zeros((n, k))
    counted = np.zeros(n)
    hu, hv = np.empty(nb), np.empty(nb)
    c2 = _CAUCHY * _CAUCHY
    cap = c2 * math.log1p(_REACH * _REACH / c2)
    for r in range(n):
        base = particles[r] * ints[2]
        cx, cy = _shift(rows[r, 0], rows[r, 1], floats)
        ct = rows[r, 2]
        au, av = rows[r, 3], rows[r, 4]
        _turn(ct, hit[:, 0], hit[:, 1], hu, hv)
        c, s = math.cos(ct), math.sin(ct)
        for b in range(nb):
            su, sv = normals[b, 0], normals[b, 1]
            nu, nv = c * su - s * sv, s * su + c * sv
            if (su == 0.0 and sv == 0.0) or abs(nu * au + nv * av) < facing:
                continue
            counted[r] += 1.0
            for j in range(k):
                t = rows[r, 5 + j] / d
                eu, ev = hu[b] + cx + t * au, hv[b] + cy + t * av
                code, trow, tcol, lrow, lcol, _, _ = _code_at(eu, ev, base, maps[1], maps[0],
                                                              ints)
                if code == 0:
                    cost[r, j] += cap
                    continue
                fu, fv, off_c, off_r = _matched_mean(code, trow, tcol, lrow, lcol, base, maps)
                ru = eu - ((math.floor(eu) + off_c) + fu)
                rv = ev - ((math.floor(ev) + off_r) + fv)
                res2 = min((nu * ru + nv * rv) ** 2, _REACH * _REACH)
                cost[r, j] += c2 * math.log1p(res2 / c2)
    return cost, counted
