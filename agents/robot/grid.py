"""Log-odds occupancy grids, one per particle, stored as one stacked array.

Theory of operation
-------------------
All particle maps share one geometry (origin, resolution ``delta``, shape) and live
in stacked arrays indexed ``[slot, row, col]``: the log-odds ``data`` (``int16``),
the kernel ``field`` (``uint8``), each cell's mean hit position ``mean`` (``uint16``,
two packed 8-bit levels) and hit count ``hits`` (``uint8``); particle ``i`` owns
slot ``slot_of[i]``. Stacking is what lets scan matching and map updates index every
particle's map in one numpy gather/scatter instead of a Python loop.

Resampling (``resample``) keeps each surviving particle's slot and copies a map
only for the *extra* copies of a duplicated particle, into the slots freed by the
particles that died: exactly the copies that are needed anyway, because those
duplicates diverge at the next map update.

Ray casting (``trace_rays``) enumerates the cells of every beam at once with an
integer DDA (cell ``t`` of a ray of ``n = max(|dx|, |dy|)`` steps is
``start + floor(t * d / n + 1/2)``), the same cells a Bresenham traversal visits.
A scan changes each cell at most once: hit cells get ``+l_occ``, cells only
traversed get ``+l_free`` (both clamped to ``[l_min, l_max]``). The loop over the
kernel offsets in ``_refresh_field`` runs over the (2k+1)^2 offsets, not cells.

Row index = y, column index = x; cell ``(row, col)`` covers
``[x0 + col*delta, x0 + (col+1)*delta) x [y0 + row*delta, ...)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]

UNKNOWN = np.int8(-1)
FREE = np.int8(0)
OCCUPIED = np.int8(100)
# Log-odds are stored as int16 in units of 1/LOGODDS_SCALE.
LOGODDS_SCALE = 100
# Mean hit position inside a cell: per axis an integer 0..MEAN_LEVELS-1, the point
# (m + 1/2) / MEAN_LEVELS of a cell from its lower-left corner; packed as col-axis * 256
# + row-axis in one uint16 so that the scan matcher reads both with one gather.
MEAN_LEVELS = 256
CENTRE_MEAN = (MEAN_LEVELS // 2) * 256 + MEAN_LEVELS // 2
# The running mean counts at most this many hits, then becomes an exponential average
# with weight 1 / (HIT_COUNT_CAP + 1) (integer rounding would freeze it beyond).
HIT_COUNT_CAP = 15


@dataclass(frozen=True)
class GridGeometry:
    """Where a grid sits in the world: lower-left corner, cell size, rows x cols."""

    x0: float
    y0: float
    delta: float
    rows: int
    cols: int

    @staticmethod
    def covering(xmin: float, ymin: float, xmax: float, ymax: float, delta: float) -> GridGeometry:
        x0 = math.floor(xmin / delta) * delta
        y0 = math.floor(ymin / delta) * delta
        cols = math.floor((xmax - x0) / delta) + 1
        rows = math.floor((ymax - y0) / delta) + 1
        return GridGeometry(x0, y0, delta, max(rows, 1), max(cols, 1))

    @property
    def xmax(self) -> float:
        return self.x0 + self.cols * self.delta

    @property
    def ymax(self) -> float:
        return self.y0 + self.rows * self.delta

    def to_cells(self, xy: FloatArray) -> IntArray:
        """(..., 2) world points -> (..., 2) integer (col, row); may lie outside."""
        c = np.floor((xy[..., 0] - self.x0) / self.delta)
        r = np.floor((xy[..., 1] - self.y0) / self.delta)
        return np.stack([c, r], axis=-1).astype(np.int64)

    def cell_centers(self) -> tuple[FloatArray, FloatArray]:
        xs = self.x0 + (np.arange(self.cols) + 0.5) * self.delta
        ys = self.y0 + (np.arange(self.rows) + 0.5) * self.delta
        return xs.astype(np.float64), ys.astype(np.float64)

    def contains(self, xmin: float, ymin: float, xmax: float, ymax: float) -> bool:
        return xmin >= self.x0 and ymin >= self.y0 and xmax < self.xmax and ymax < self.ymax

    def offset_of(self, other: GridGeometry) -> tuple[int, int]:
        """(col, row) of ``other``'s cell (0, 0) inside this grid (same delta)."""
        return (round((other.x0 - self.x0) / self.delta), round((other.y0 - self.y0) / self.delta))


def trace_rays(start: IntArray, end: IntArray) -> tuple[IntArray, IntArray, IntArray]:
    """Cells traversed by rays ``start[k] -> end[k]`` ((K, 2) (col, row) each).

    Returns ``(cols, rows, ray)`` of every traversed cell *excluding* each ray's end
    cell, in ray order; ``ray`` says which ray a cell belongs to.
    """
    d = end - start
    n = np.maximum(np.abs(d[:, 0]), np.abs(d[:, 1]))
    total = int(n.sum())
    ray = np.repeat(np.arange(len(n)), n)
    first = np.cumsum(n) - n
    t = (np.arange(total, dtype=np.int64) - np.repeat(first, n)).astype(np.float64)
    safe = np.maximum(n, 1).astype(np.float64)
    # floor(start + 1/2 + t*d/n): rounds halves up like the integer DDA would.
    sc = np.repeat(start[:, 0] + 0.5, n)
    sr = np.repeat(start[:, 1] + 0.5, n)
    cols = np.floor(sc + t * np.repeat(d[:, 0] / safe, n)).astype(np.int64)
    rows = np.floor(sr + t * np.repeat(d[:, 1] / safe, n)).astype(np.int64)
    return cols, rows, ray


class ParticleMaps:
    """The stacked log-odds maps of all particles (see the module docstring).

    Log-odds are stored as ``int16`` in units of ``1 / LOGODDS_SCALE`` (exact integer
    arithmetic: the same updates give the same bits on every machine).

    Beside the log-odds, each slot keeps its *kernel field* (``uint8``), maintained
    incrementally: the code of a cell names the offset (``offset_lut[code]``) of the
    nearest occupied cell within ``kernel_size`` cells, 0 when there is none, and
    ``occupied_code`` when the cell itself is occupied. Scan matching reads it with one
    gather per beam instead of searching the kernel; after every map update only
    the cells around cells whose occupancy flipped are recomputed.
    """

    def __init__(self, n: int, geometry: GridGeometry, kernel_size: int = 1,
                 occ_threshold: float = 0.0) -> None:
        self.geometry = geometry
        self.data = np.zeros((n, geometry.rows, geometry.cols), dtype=np.int16)
        self.field = np.zeros((n, geometry.rows, geometry.cols), dtype=np.uint8)
        # GMapping's per-cell accumulated hit point, kept as a running mean (packed,
        # see MEAN_LEVELS) and its hit count (capped).
        self.mean = np.full((n, geometry.rows, geometry.cols), CENTRE_MEAN, dtype=np.uint16)
        self.hits = np.zeros((n, geometry.rows, geometry.cols), dtype=np.uint8)
        self.slot_of = np.arange(n, dtype=np.int64)
        # Rows and columns [r0, r1) x [c0, c1) that ``integrate`` has written in any
        # slot (None before the first scan: then resampling copies whole maps).
        # Outside it every slot holds the initial values, so copies skip it.
        self.written: tuple[int, int, int, int] | None = None
        self.occ_threshold = round(occ_threshold * LOGODDS_SCALE)
        k = int(kernel_size)
        # Offsets ordered farthest first: code = position + 1, so a larger code means a
        # nearer occupied cell and the field is a plain maximum over the kernel.
        offsets = sorted(((dr, dc) for dr in range(-k, k + 1) for dc in range(-k, k + 1)),
                         key=lambda o: (-(o[0] * o[0] + o[1] * o[1]), o))
        self._offsets = np.array(offsets, dtype=np.int64)
        self._offset_code = np.arange(1, len(offsets) + 1, dtype=np.uint8)
        self.occupied_code = len(offsets)  # the (0, 0) offset comes last
        # offset_lut[code] = (d_row, d_col) of the nearest occupied cell; row 0 unused.
        self.offset_lut = np.vstack([np.zeros((1, 2), dtype=np.int64), self._offsets])

    @property
    def n(self) -> int:
        return len(self.slot_of)

    def logodds(self, particle: int) -> NDArray[np.float32]:
        raw = self.data[self.slot_of[particle]]
        return np.asarray(raw, dtype=np.float32) / np.float32(LOGODDS_SCALE)

    def occupancy(self, particle: int, occ_threshold: float | None = None) -> NDArray[np.int8]:
        """-1 unknown (never updated or back at 0), 0 free, 100 occupied."""
        raw = self.data[self.slot_of[particle]]
        out = np.full(raw.shape, UNKNOWN, dtype=np.int8)
        out[raw < 0] = FREE
        out[raw > self.occ_threshold] = OCCUPIED
        return out

    def ensure_contains(self, xmin: float, ymin: float, xmax: float, ymax: float,
                        margin: float = 10.0) -> bool:
        """Grow every map (deterministically) so the box fits; True if it grew."""
        g = self.geometry
        if g.contains(xmin, ymin, xmax, ymax):
            return False
        new = GridGeometry.covering(
            min(g.x0, xmin - margin), min(g.y0, ymin - margin),
            max(g.xmax, xmax + margin), max(g.ymax, ymax + margin), g.delta,
        )
        dc, dr = new.offset_of(g)
        for name in ("data", "field", "mean", "hits"):
            old = getattr(self, name)
            fill = CENTRE_MEAN if name == "mean" else 0
            grown = np.full((old.shape[0], new.rows, new.cols), fill, dtype=old.dtype)
            grown[:, dr:dr + g.rows, dc:dc + g.cols] = old
            setattr(self, name, grown)
        self.geometry = new
        if self.written is not None:
            r0, r1, c0, c1 = self.written
            self.written = (r0 + dr, r1 + dr, c0 + dc, c1 + dc)
        return True

    def resample(self, indices: IntArray) -> int:
        """Particle ``i`` becomes a copy of old particle ``indices[i]``; returns maps copied."""
        indices = np.asarray(indices, dtype=np.int64)
        old_slots = self.slot_of
        _, first = np.unique(indices, return_index=True)
        is_first = np.zeros(len(indices), dtype=bool)
        is_first[first] = True
        new_slots = np.empty(len(indices), dtype=np.int64)
        new_slots[is_first] = old_slots[indices[is_first]]
        free = np.setdiff1d(old_slots, new_slots[is_first], assume_unique=True)
        dup = np.flatnonzero(~is_first)
        new_slots[dup] = free[: len(dup)]
        if len(dup):
            src = old_slots[indices[dup]]
            g = self.geometry
            r0, r1, c0, c1 = self.written or (0, g.rows, 0, g.cols)
            for name in ("data", "field", "mean", "hits"):
                arr = getattr(self, name)
                arr[new_slots[dup], r0:r1, c0:c1] = arr[src, r0:r1, c0:c1]
        self.slot_of = new_slots
        return len(dup)

    def integrate(self, cell_start: IntArray, cell_end: IntArray, is_hit: NDArray[np.bool_],
                  l_occ: float, l_free: float, l_min: float, l_max: float,
                  end_xy: FloatArray | None = None) -> None:
        """Integrate one scan per particle.

        ``cell_start`` (N, 2): each particle's sensor cell; ``cell_end`` (N, B, 2): each
        beam's end cell (already clipped to the usable range); ``is_hit`` (N, B): the
        beam ended on an obstacle (False for max-range beams: they only clear).
        ``end_xy`` (N, B, 2): the beams' continuous end points in the world, folded
        into the hit cells' mean hit position (the cell centre when not given).
        All cells must lie inside the grid (call ``ensure_contains`` first).
        """
        b = is_hit.shape[1]
        self._mark_written(cell_start, cell_end.reshape(-1, 2))
        cols_total = self.geometry.cols
        plane = self.geometry.rows * cols_total
        starts = np.repeat(cell_start, b, axis=0)
        ends = cell_end.reshape(-1, 2)
        cols, rows, ray = trace_rays(starts, ends)
        free_idx = self.slot_of[ray // b] * plane + rows * cols_total + cols
        # The end cell of a max-range beam is free space too.
        miss = ~is_hit.reshape(-1)
        end_slot = np.repeat(self.slot_of, b)
        end_idx = end_slot * plane + ends[:, 1] * cols_total + ends[:, 0]
        free_idx = np.concatenate([free_idx, end_idx[miss]])
        hit_idx = end_idx[~miss]
        lo, hi = round(l_min * LOGODDS_SCALE), round(l_max * LOGODDS_SCALE)
        flat = self.data.reshape(-1)
        before_free = flat[free_idx]
        before_hit = flat[hit_idx]
        # Fancy-index assignment writes a duplicated index once: one update per scan;
        # hits are written last, so a cell both traversed and hit counts as a hit.
        flat[free_idx] = np.clip(before_free.astype(np.int32) + round(l_free * LOGODDS_SCALE),
                                 lo, hi)
        flat[hit_idx] = np.clip(before_hit.astype(np.int32) + round(l_occ * LOGODDS_SCALE),
                                lo, hi)
        if end_xy is not None and len(hit_idx):
            g = self.geometry
            pts = end_xy.reshape(-1, 2)[~miss]
            cells = ends[~miss]
            level = np.stack([(pts[:, 0] - g.x0) / g.delta - cells[:, 0],
                              (pts[:, 1] - g.y0) / g.delta - cells[:, 1]], axis=1)
            self._add_hits(hit_idx, np.clip(np.floor(level * MEAN_LEVELS), 0,
                                            MEAN_LEVELS - 1).astype(np.int32))
        touched = np.concatenate([free_idx, hit_idx])
        was = np.concatenate([before_free, before_hit]) > self.occ_threshold
        flipped = touched[was != (flat[touched] > self.occ_threshold)]
        if len(flipped):
            self._refresh_field(np.unique(flipped))

    def _mark_written(self, *cells: IntArray) -> None:
        """Grow ``written`` over (col, row) cells, their rays and kernel neighbours."""
        if not any(len(c) for c in cells):
            return
        allc = np.concatenate([c for c in cells if len(c)])
        k = int(np.abs(self._offsets).max())
        g = self.geometry
        r0 = max(int(allc[:, 1].min()) - k, 0)
        r1 = min(int(allc[:, 1].max()) + k + 1, g.rows)
        c0 = max(int(allc[:, 0].min()) - k, 0)
        c1 = min(int(allc[:, 0].max()) + k + 1, g.cols)
        if self.written is not None:
            w = self.written
            r0, r1, c0, c1 = min(r0, w[0]), max(r1, w[1]), min(c0, w[2]), max(c1, w[3])
        self.written = (r0, r1, c0, c1)

    def _add_hits(self, idx: IntArray, level: NDArray[np.int32]) -> None:
        """Fold hit points (quantised, (K, 2) col/row levels) into the cells' means.

        A cell hit by several beams of one scan takes one of them (a scan changes a cell
        once); integer arithmetic, rounding half up, so the result is exact.
        """
        mean, hits = self.mean.reshape(-1), self.hits.reshape(-1)
        packed = mean[idx].astype(np.int32)
        old = np.stack([packed >> 8, packed & 0xFF], axis=1)
        n1 = hits[idx].astype(np.int32)[:, None] + 1
        new = old + np.floor_divide(2 * (level - old) + n1, 2 * n1)
        mean[idx] = (new[:, 0] * 256 + new[:, 1]).astype(np.uint16)
        hits[idx] = np.minimum(n1[:, 0], HIT_COUNT_CAP).astype(np.uint8)

    def mean_hit(self, particle: int) -> tuple[FloatArray, FloatArray]:
        """World (x, y) of every cell's mean hit position (cell centre if never hit)."""
        g = self.geometry
        packed = self.mean[self.slot_of[particle]].astype(np.int64)
        cols, rows = np.meshgrid(np.arange(g.cols), np.arange(g.rows))
        x = g.x0 + (cols + ((packed >> 8) + 0.5) / MEAN_LEVELS) * g.delta
        y = g.y0 + (rows + ((packed & 0xFF) + 0.5) / MEAN_LEVELS) * g.delta
        return x.astype(np.float64), y.astype(np.float64)

    def _refresh_field(self, flipped: IntArray) -> None:
        """Recompute the kernel field around cells whose occupancy flipped."""
        g = self.geometry
        plane = g.rows * g.cols
        slot, rest = np.divmod(flipped, plane)
        r, c = np.divmod(rest, g.cols)
        ar = (r[:, None] + self._offsets[None, :, 0]).reshape(-1)
        ac = (c[:, None] + self._offsets[None, :, 1]).reshape(-1)
        aslot = np.repeat(slot, len(self._offsets))
        ok = (ar >= 0) & (ar < g.rows) & (ac >= 0) & (ac < g.cols)
        ar, ac, aslot = ar[ok], ac[ok], aslot[ok]
        affected = np.unique(aslot * plane + ar * g.cols + ac)
        aslot, rest = np.divmod(affected, plane)
        ar, ac = np.divmod(rest, g.cols)
        flat = self.data.reshape(-1)
        code = np.zeros(len(affected), dtype=np.uint8)
        for (dr, dc), value in zip(self._offsets, self._offset_code, strict=True):
            nr, nc = ar + dr, ac + dc
            inside = (nr >= 0) & (nr < g.rows) & (nc >= 0) & (nc < g.cols)
            idx = aslot * plane + np.clip(nr, 0, g.rows - 1) * g.cols + np.clip(nc, 0, g.cols - 1)
            occ = inside & (flat[idx] > self.occ_threshold)
            np.maximum(code, np.where(occ, value, 0).astype(np.uint8), out=code)
        self.field.reshape(-1)[affected] = code


def occupancy_from_logodds(lo: NDArray[np.float32], occ_threshold: float = 0.0) -> NDArray[np.int8]:
    out = np.full(lo.shape, UNKNOWN, dtype=np.int8)
    out[lo < 0] = FREE
    out[(lo > occ_threshold)] = OCCUPIED
    return out
