"""Log-odds occupancy grids, one per particle, as copy-on-write tiles.

Theory of operation
-------------------
All particle maps share one geometry (origin, resolution ``delta``, shape). Each
particle's map is a table of references (``ParticleMaps.table[particle, tile_row,
tile_col]``) to fixed-size tiles of ``T x T`` cells (``T = 2 ** TILE_SHIFT``) in one
shared tile pool per layer: the log-odds ``data`` (``int16``), the kernel ``field``
(``uint8``), each cell's mean hit position ``mean`` (``uint16``, two packed 8-bit
levels) and hit count ``hits`` (``uint8``). Tile 0 is the shared empty tile (unknown
space). Each tile has a reference count. As in GMapping, which shares map patches
between particles:

- resampling copies only the tile tables (a duplicate shares every tile of its
  source; no cell is copied);
- a map update first makes each tile it writes private (copy on write): a tile held
  by several particles is copied for each writer, except that when all its holders
  write it at once the first keeps it;
- growing the grid only pads the tile tables with the empty tile.

Scan matching and map updates index every particle's map the same way: cell
``(row, col)`` of particle ``p`` is pool cell
``table[p, row >> s, col >> s] * T * T + (row & (T - 1)) * T + (col & (T - 1))``
(tile-grid coordinates, see ``ParticleMaps``).

Ray casting (compiled in ``map_kernel``, on the DDA of ``agents.grid.ray_kernel``) walks
the cells of every beam with an integer DDA (cell ``t`` of a ray of ``n = max(|dx|, |dy|)`` steps is
``start + floor(t * d / n + 1/2)``), the same cells a Bresenham traversal visits.
A scan changes each cell at most once: hit cells get ``+l_occ``, cells only
traversed get ``+l_free`` (both clamped to ``[l_min, l_max]``). Copy on write, the
kernel field and the mean hit positions stay numpy (they touch far fewer cells).
The loop over the kernel offsets in ``_refresh_field`` runs over the (2k+1)^2
offsets, not cells.

Row index = y, column index = x; cell ``(row, col)`` covers
``[x0 + col*delta, x0 + (col+1)*delta) x [y0 + row*delta, ...)``.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.grid.geometry import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    FloatArray,
    GridGeometry,
    Index,
    IntArray,
)
from agents.grid.ray_kernel import ray_cell_count
from agents.robot.kernel_threads import run_all, shares, threads
from agents.robot.map_kernel import touch_tiles, trace_into, update_into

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
#: Fewer rays than this per thread are not worth a hand-over (the map update).
MIN_RAYS_PER_THREAD = 1000


# Tiles: TILE_SHIFT = 5 means 32 x 32 cells per tile.
TILE_SHIFT = 5
# Tile 0 is the shared empty tile (initial values everywhere); it is never written.
EMPTY_TILE = 0
_NEVER_PRIVATE = np.iinfo(np.int64).max // 2  # tile 0's reference count: always shared
LAYERS = ("data", "field", "mean", "hits")
_LAYER_INIT = {"data": 0, "field": 0, "mean": CENTRE_MEAN, "hits": 0, "nmask": 0}
_LAYER_DTYPE = {"data": np.int16, "field": np.uint8, "mean": np.uint16, "hits": np.uint8,
                "nmask": np.uint16}


class ParticleMaps:
    """The log-odds maps of all particles as copy-on-write tiles (module docstring).

    Log-odds are stored as ``int16`` in units of ``1 / LOGODDS_SCALE`` (exact integer
    arithmetic: the same updates give the same bits on every machine).

    Storage: four tile pools ``data``, ``field``, ``mean``, ``hits``, each of shape
    ``(capacity, T * T)`` (``T = 2 ** tile_shift`` cells per tile side), and a tile
    table ``table[particle, tile_row, tile_col]`` naming each particle's tiles, with a
    reference count per tile. Geometry cell ``(row, col)`` is cell
    ``(row + row_off, col + col_off)`` of the tile grid; a ring of at least one tile
    around the geometry always holds the empty tile, so a clipped lookup of any
    point outside the map reads unknown space.

    Beside the log-odds, each cell keeps its *kernel field* (``uint8``), maintained
    incrementally: the code of a cell names the offset (``offset_lut[code]``) of the
    nearest occupied cell within ``kernel_size`` cells, 0 when there is none, and
    ``occupied_code`` when the cell itself is occupied. Scan matching reads it with one
    gather per beam instead of searching the kernel; after every map update only
    the cells around cells whose occupancy flipped are recomputed.

    With ``neighbour_mask`` a fifth layer ``nmask`` (``uint16``, kernel_size <= 1) keeps
    per cell which of its kernel cells are occupied: bit ``code - 1`` for the offset
    ``offset_lut[code]``, so the field is the bit length of the mask. The symmetric
    free-cell test (scan_matcher) reads it.
    """

    def __init__(self, n: int, geometry: GridGeometry, kernel_size: int = 1,
                 occ_threshold: float = 0.0, tile_shift: int = TILE_SHIFT,
                 neighbour_mask: bool = False) -> None:
        self.geometry = geometry
        self.tile_shift = int(tile_shift)
        self.tile = 1 << self.tile_shift
        self.tile_mask = self.tile - 1
        t = self.tile
        self.row_off = self.col_off = t
        self.tile_rows = -(-(t + geometry.rows) // t) + 1
        self.tile_cols = -(-(t + geometry.cols) // t) + 1
        # int32 tile ids (the pool is capped below 2**31 cells, see _alloc): the scan
        # matcher's index arithmetic then runs on int32.
        self.table = np.zeros((n, self.tile_rows, self.tile_cols), dtype=np.int32)
        capacity = 64
        self.data = np.zeros((capacity, t * t), dtype=np.int16)
        self.field = np.zeros((capacity, t * t), dtype=np.uint8)
        # GMapping's per-cell accumulated hit point, kept as a running mean (packed,
        # see MEAN_LEVELS) and its hit count (capped).
        self.mean = np.full((capacity, t * t), CENTRE_MEAN, dtype=np.uint16)
        self.hits = np.zeros((capacity, t * t), dtype=np.uint8)
        self.layers: tuple[str, ...] = LAYERS + (("nmask",) if neighbour_mask else ())
        if neighbour_mask:
            if kernel_size > 1:
                raise ValueError("neighbour_mask needs kernel_size <= 1 (16 bits)")
            self.nmask = np.zeros((capacity, t * t), dtype=np.uint16)
        self.refcount = np.zeros(capacity, dtype=np.int64)
        self.refcount[EMPTY_TILE] = _NEVER_PRIVATE
        # Free tiles, used as a stack (popped from the end: lowest ids first).
        self._free = np.arange(capacity - 1, 0, -1, dtype=np.int64)
        self.tiles_copied = 0  # copy-on-write copies so far
        if not occ_threshold >= 0:
            raise ValueError("occ_threshold must be >= 0 (unknown space is not occupied)")
        self.occ_threshold = round(occ_threshold * LOGODDS_SCALE)
        k = int(kernel_size)
        if k >= t:
            raise ValueError(f"kernel_size {k} must be smaller than the tile side {t}")
        # Offsets ordered farthest first: code = position + 1, so a larger code means a
        # nearer occupied cell and the field is a plain maximum over the kernel.
        offsets = sorted(((dr, dc) for dr in range(-k, k + 1) for dc in range(-k, k + 1)),
                         key=lambda o: (-(o[0] * o[0] + o[1] * o[1]), o))
        self._offsets = np.array(offsets, dtype=np.int64)
        self._offset_code = np.arange(1, len(offsets) + 1, dtype=np.uint8)
        self.occupied_code = len(offsets)  # the (0, 0) offset comes last
        # offset_lut[code] = (d_row, d_col) of the nearest occupied cell; row 0 unused.
        self.offset_lut = np.vstack([np.zeros((1, 2), dtype=np.int64), self._offsets])
        self.offset_row = self.offset_lut[:, 0].astype(np.int32)
        self.offset_col = self.offset_lut[:, 1].astype(np.int32)

    # ------------------------------------------------------------------ queries
    @property
    def n(self) -> int:
        return self.table.shape[0]

    @property
    def capacity(self) -> int:
        return self.data.shape[0]

    @property
    def tiles_in_use(self) -> int:
        """Distinct private or shared tiles referenced by some particle (not tile 0)."""
        return self.capacity - 1 - len(self._free)

    @property
    def nbytes(self) -> int:
        """Bytes held by the tile pools and the table (the maps' memory)."""
        return int(sum(getattr(self, name).nbytes for name in self.layers) + self.table.nbytes
                   + self.refcount.nbytes)

    def layer(self, name: str, particle: int) -> NDArray[np.generic]:
        """A copy of one particle's ``data``/``field``/``mean``/``hits`` as (rows, cols)."""
        return self._assemble(getattr(self, name), particle)

    def _assemble(self, pool: NDArray[np.generic], particle: int,
                  transform: Callable[[NDArray[np.generic]], NDArray[np.generic]] | None = None,
                  ) -> NDArray[np.generic]:
        """One particle's grid (rows, cols) gathered from its tiles in ``pool``.

        ``transform`` maps the gathered tiles (cellwise) before they are laid out.
        """
        g, t, s = self.geometry, self.tile, self.tile_shift
        tr0, tr1 = self.row_off >> s, ((self.row_off + g.rows - 1) >> s) + 1
        tc0, tc1 = self.col_off >> s, ((self.col_off + g.cols - 1) >> s) + 1
        tiles = self.table[particle, tr0:tr1, tc0:tc1].reshape(-1)
        block = np.take(pool, tiles, axis=0)
        if transform is not None:
            block = transform(block)
        full = block.reshape(tr1 - tr0, tc1 - tc0, t, t).transpose(0, 2, 1, 3).reshape(
            (tr1 - tr0) * t, (tc1 - tc0) * t)
        r0, c0 = self.row_off - tr0 * t, self.col_off - tc0 * t
        return np.ascontiguousarray(full[r0:r0 + g.rows, c0:c0 + g.cols])

    def logodds(self, particle: int) -> NDArray[np.float32]:
        raw = self.layer("data", particle)
        return np.asarray(raw, dtype=np.float32) / np.float32(LOGODDS_SCALE)

    def occupancy(self, particle: int, occ_threshold: float | None = None) -> NDArray[np.int8]:
        """-1 unknown (never updated or back at 0), 0 free, 100 occupied."""
        return self._assemble(self.data, particle, self._occupancy_of)  # type: ignore[return-value]

    def _occupancy_of(self, raw: NDArray[Any]) -> NDArray[np.int8]:
        # The masks are disjoint (occ_threshold >= 0): -1 + free + 101 * occupied in
        # int8, one pass each.
        out: NDArray[np.int8] = (raw < 0).view(np.int8) - np.int8(1)
        out += (raw > self.occ_threshold).view(np.int8) * np.int8(101)
        return out

    def shared_tiles(self, a: int, b: int) -> int:
        """How many tile positions particles ``a`` and ``b`` hold in common (not tile 0)."""
        ta, tb = self.table[a], self.table[b]
        return int(np.count_nonzero((ta == tb) & (ta != EMPTY_TILE)))

    # ------------------------------------------------------------ tile plumbing
    def _tile_keys(self, particle: Index, rows: Index, cols: Index) -> Index:
        """Flat table positions of tile-grid cells (rows, cols) of ``particle``."""
        s = self.tile_shift
        keys: Index = (particle * self.tile_rows + (rows >> s)) * self.tile_cols + (cols >> s)
        return keys

    def _pool_index(self, tiles: Index, rows: Index, cols: Index) -> Index:
        """Flat pool index of tile-grid cells (rows, cols) that lie in ``tiles``."""
        s, m = self.tile_shift, self.tile_mask
        index: Index = (tiles << (2 * s)) | ((rows & m) << s) | (cols & m)
        return index

    def _alloc(self, k: int) -> IntArray:
        if k > len(self._free):
            old = self.capacity
            new = max(old + old // 2, old + k - len(self._free) + 64)
            if new * self.tile * self.tile >= 2**31:
                raise MemoryError(f"tile pool of {new} tiles exceeds 2**31 cells")
            for name in self.layers:
                # In place (realloc): no second copy of the pools at the peak. Nothing
                # keeps a view of a pool between calls, so the reference check is moot.
                arr = getattr(self, name)
                arr.resize((new, arr.shape[1]), refcheck=False)
                if _LAYER_INIT[name]:
                    arr[old:] = _LAYER_INIT[name]
            self.refcount.resize(new, refcheck=False)
            self._free = np.concatenate([np.arange(new - 1, old - 1, -1, dtype=np.int64),
                                         self._free])
        ids = self._free[len(self._free) - k:][::-1].copy()
        self._free = self._free[: len(self._free) - k]
        return ids

    def _unshare(self, keys: IntArray) -> None:
        """Make the tiles at flat table positions ``keys`` (unique) private: copy on write.

        A tile held by several particles is copied for each writer, except that when
        every holder writes it at once, the first writer keeps the original. The empty
        tile is always copied.
        """
        flat = self.table.reshape(-1)
        tiles = flat[keys]
        shared = self.refcount[tiles] != 1
        if not shared.any():
            return
        keys, tiles = keys[shared], tiles[shared]
        uniq, first, counts = np.unique(tiles, return_index=True, return_counts=True)
        keep = (uniq != EMPTY_TILE) & (self.refcount[uniq] == counts)
        copy = np.ones(len(tiles), dtype=bool)
        copy[first[keep]] = False
        keys, tiles = keys[copy], tiles[copy]
        if not len(keys):
            return
        new = self._alloc(len(keys))
        for name in self.layers:
            arr = getattr(self, name)
            arr[new] = arr[tiles]
        self.refcount[new] = 1
        self.refcount -= np.bincount(tiles, minlength=self.capacity)
        self.refcount[EMPTY_TILE] = _NEVER_PRIVATE
        flat[keys] = new
        self.tiles_copied += len(keys)

    def _recount(self) -> None:
        counts = np.bincount(self.table.reshape(-1), minlength=self.capacity)
        counts[EMPTY_TILE] = _NEVER_PRIVATE
        self.refcount = counts.astype(np.int64)
        self._free = np.flatnonzero(counts == 0)[::-1].astype(np.int64)

    # ------------------------------------------------------------------ updates
    def ensure_contains(self, xmin: float, ymin: float, xmax: float, ymax: float,
                        margin: float = 10.0) -> bool:
        """Grow every map (deterministically) so the box fits; True if it grew.

        Only the tile table grows (new positions hold the empty tile); no cell moves.
        """
        g = self.geometry
        if g.contains(xmin, ymin, xmax, ymax):
            return False
        new = GridGeometry.covering(
            min(g.x0, xmin - margin), min(g.y0, ymin - margin),
            max(g.xmax, xmax + margin), max(g.ymax, ymax + margin), g.delta,
        )
        dc, dr = new.offset_of(g)
        t = self.tile
        ro, co = self.row_off - dr, self.col_off - dc
        top = max(0, -(-(t - ro) // t))
        left = max(0, -(-(t - co) // t))
        ro, co = ro + top * t, co + left * t
        rows_needed = -(-(ro + new.rows) // t) + 1
        cols_needed = -(-(co + new.cols) // t) + 1
        bottom = max(0, rows_needed - (self.tile_rows + top))
        right = max(0, cols_needed - (self.tile_cols + left))
        self.table = np.pad(self.table, ((0, 0), (top, bottom), (left, right)),
                            constant_values=EMPTY_TILE)
        self.tile_rows, self.tile_cols = self.table.shape[1], self.table.shape[2]
        if self.table.size >= 2**31:
            raise MemoryError("tile table exceeds 2**31 entries (int32 keys)")
        self.row_off, self.col_off = ro, co
        self.geometry = new
        self._refresh_old_border(ro + dr, co + dc, g.rows, g.cols)
        return True

    def _refresh_old_border(self, r0: int, c0: int, rows: int, cols: int) -> None:
        """After growing: kernel field of the cells just outside the old grid.

        Those cells were outside the grid, so no field update reached them; they only
        need one where an occupied cell lies within the kernel inside the old border
        (the map update keeps hits away from the border, so normally there is none).
        """
        k = int(np.abs(self._offsets).max()) if len(self._offsets) else 0
        if k == 0:
            return
        br, bc = _border_band(r0, c0, rows, cols, k)
        n = self.n
        p = np.repeat(np.arange(n, dtype=np.int64), len(br))
        br, bc = np.tile(br, n), np.tile(bc, n)
        idx = self._pool_index(np.take(self.table.reshape(-1), self._tile_keys(p, br, bc)),
                               br, bc)
        occupied = np.take(self.data.reshape(-1), idx) > self.occ_threshold
        if occupied.any():
            self._refresh_field(p[occupied], br[occupied], bc[occupied])

    def resample(self, indices: IntArray) -> int:
        """Particle ``i`` becomes a copy of old particle ``indices[i]``.

        Only tile tables are copied: the duplicates share every tile until one of them
        writes it. Returns the number of duplicated particles (now sharing tiles).
        """
        indices = np.asarray(indices, dtype=np.int64)
        self.table = self.table[indices]
        self._recount()
        return len(indices) - len(np.unique(indices))

    def set_layer(self, name: str, particle: int, rows: IntArray, cols: IntArray,
                  values: NDArray[np.generic]) -> None:
        """Write raw cells of one particle's layer (copy on write); for tests and tools.

        Does not refresh the kernel field.
        """
        r = np.asarray(rows, dtype=np.int64) + self.row_off
        c = np.asarray(cols, dtype=np.int64) + self.col_off
        p = np.full(r.shape, particle, dtype=np.int64)
        keys = self._tile_keys(p, r, c)
        self._unshare(np.unique(keys))
        idx = self._pool_index(self.table.reshape(-1)[keys], r, c)
        getattr(self, name).reshape(-1)[idx] = values

    def integrate(self, cell_start: IntArray, cell_end: IntArray, is_hit: NDArray[np.bool_],
                  l_occ: float, l_free: float, l_min: float, l_max: float,
                  end_xy: FloatArray | None = None, free_end: IntArray | None = None
                  ) -> None:
        """Integrate one scan per particle.

        ``cell_start`` (N, 2): each particle's sensor cell; ``cell_end`` (N, B, 2): each
        beam's end cell (already clipped to the usable range); ``is_hit`` (N, B): the
        beam ended on an obstacle (False for max-range beams: they only clear).
        ``end_xy`` (N, B, 2): the beams' continuous end points in the world, folded
        into the hit cells' mean hit position (the cell centre when not given).
        ``free_end`` (N, B, 2): where each beam stops clearing (its cells before that one
        are traversed; default: ``cell_end``), on the beam and not past its end cell.
        All cells must lie inside the grid (call ``ensure_contains`` first).
        """
        n, b = is_hit.shape
        starts = np.ascontiguousarray(np.repeat(cell_start, b, axis=0), dtype=np.int64)
        ends = np.ascontiguousarray(cell_end.reshape(-1, 2), dtype=np.int64)
        traced = ends if free_end is None else np.ascontiguousarray(free_end.reshape(-1, 2),
                                                                    dtype=np.int64)
        end_part = np.repeat(np.arange(n, dtype=np.int32), b)
        labels = end_part.astype(np.int64)
        geo = np.array([self.row_off, self.col_off, self.tile_shift, self.tile_rows,
                        self.tile_cols], dtype=np.int64)
        # Cells in int32 (the tile grid and the pool stay below 2**31, see _alloc).
        erows = (ends[:, 1] + self.row_off).astype(np.int32)
        ecols = (ends[:, 0] + self.col_off).astype(np.int32)
        # The rays (particle-major) cut into runs of whole particles, one per thread:
        # after copy on write no two particles write the same cell or tile-table entry.
        runs = [(p0 * b, p1 * b) for p0, p1 in
                shares(n, min(threads(), n * b // MIN_RAYS_PER_THREAD))]
        # Copy on write: every tile this scan writes becomes private first.
        touched = np.zeros(self.table.size, dtype=bool)
        run_all([partial(touch_tiles, starts[r0:r1], traced[r0:r1], labels[r0:r1], geo,
                         touched) for r0, r1 in runs])
        end_keys = self._tile_keys(end_part, erows, ecols)
        if free_end is not None:  # the end cells, past where the traced rays stop
            touched[end_keys] = True
        self._unshare(np.flatnonzero(touched))
        table = self.table.reshape(-1)
        at = np.cumsum([0, *(ray_cell_count(starts[r0:r1], traced[r0:r1])
                             for r0, r1 in runs)])
        nt = int(at[-1])
        part, rows, cols = (np.empty(nt, dtype=np.int32) for _ in range(3))
        trace_idx = np.empty(nt, dtype=np.int64)
        run_all([partial(trace_into, starts[r0:r1], traced[r0:r1], labels[r0:r1], geo, table,
                         part[c0:c1], rows[c0:c1], cols[c0:c1], trace_idx[c0:c1])
                 for (r0, r1), c0, c1 in zip(runs, at[:-1], at[1:], strict=True)])
        end_idx: IntArray = np.asarray(
            self._pool_index(np.take(table, end_keys).astype(np.int64), erows, ecols),
            dtype=np.int64)
        # The end cell of a max-range beam is free space too.
        miss = ~is_hit.reshape(-1)
        miss_idx, hit_idx = end_idx[miss], end_idx[~miss]
        lo, hi = round(l_min * LOGODDS_SCALE), round(l_max * LOGODDS_SCALE)
        # One update per cell per scan; hits are written last, so a cell both traversed
        # and hit counts as a hit (map_kernel.update_into). A hit only raises a cell,
        # so ``gained`` is exact. A free update only lowers a cell; ``lost`` may also
        # flag a cell that a hit raised again (then its neighbours are recomputed for
        # nothing, still correctly). ``lost``: the traversed cells, then the ends of
        # max-range beams.
        lost = np.empty(nt + len(miss_idx), dtype=bool)
        gained = np.empty(len(hit_idx), dtype=bool)
        misses = np.concatenate([[0], np.cumsum(miss)])
        flat = self.data.reshape(-1)
        jobs = []
        for (r0, r1), c0, c1 in zip(runs, at[:-1], at[1:], strict=True):
            m0, m1 = int(misses[r0]), int(misses[r1])
            h0, h1 = r0 - m0, r1 - m1
            jobs.append(partial(update_into, flat, trace_idx[c0:c1], miss_idx[m0:m1],
                                hit_idx[h0:h1], round(l_free * LOGODDS_SCALE),
                                round(l_occ * LOGODDS_SCALE), lo, hi, self.occ_threshold,
                                lost[c0:c1], lost[nt + m0:nt + m1], gained[h0:h1]))
        run_all(jobs)
        if end_xy is not None and len(hit_idx):
            g = self.geometry
            pts = end_xy.reshape(-1, 2)[~miss]
            cells = ends[~miss]
            level = np.stack([(pts[:, 0] - g.x0) / g.delta - cells[:, 0],
                              (pts[:, 1] - g.y0) / g.delta - cells[:, 1]], axis=1)
            self._add_hits(hit_idx, np.clip(np.floor(level * MEAN_LEVELS), 0,
                                            MEAN_LEVELS - 1).astype(np.int32))
        if gained.any():
            hp, hr, hc = end_part[~miss], erows[~miss], ecols[~miss]
            self._field_gain(hp[gained], hr[gained], hc[gained])
        if lost.any():
            nt = len(trace_idx)
            lt, le = lost[:nt], lost[nt:]
            self._refresh_field(np.concatenate([part[lt], end_part[miss][le]]),
                                np.concatenate([rows[lt], erows[miss][le]]),
                                np.concatenate([cols[lt], ecols[miss][le]]))

    def _field_gain(self, part: Index, r: Index, c: Index) -> None:
        """Kernel field update for tile-grid cells that became occupied.

        A cell ``x`` whose kernel neighbour ``x + o`` became occupied gets code
        ``max(code, code_o)``: no recomputation. For one offset the cells ``x = y - o``
        of distinct ``y`` are distinct, so one gather/scatter per offset is exact.
        """
        g = self.geometry
        r0, r1 = self.row_off, self.row_off + g.rows
        c0, c1 = self.col_off, self.col_off + g.cols
        per_offset = []
        for dr, dc in self._offsets:
            xr, xc = r - dr, c - dc
            ok = (xr >= r0) & (xr < r1) & (xc >= c0) & (xc < c1)
            per_offset.append((part[ok], xr[ok], xc[ok]))
        # Kernel neighbours may lie in tiles that no ray touched: make them private.
        marks = np.zeros(self.table.size, dtype=bool)
        for p, xr, xc in per_offset:
            marks[self._tile_keys(p, xr, xc)] = True
        self._unshare(np.flatnonzero(marks))
        table = self.table.reshape(-1)
        field = self.field.reshape(-1)
        nmask = self.nmask.reshape(-1) if "nmask" in self.layers else None
        for (p, xr, xc), value in zip(per_offset, self._offset_code, strict=True):
            idx = self._pool_index(np.take(table, self._tile_keys(p, xr, xc)), xr, xc)
            field[idx] = np.maximum(np.take(field, idx), value)
            if nmask is not None:
                nmask[idx] = np.take(nmask, idx) | np.uint16(1 << (int(value) - 1))

    def _add_hits(self, idx: Index, level: NDArray[np.int32]) -> None:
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
        packed = self.layer("mean", particle).astype(np.int64)
        cols, rows = np.meshgrid(np.arange(g.cols), np.arange(g.rows))
        x = g.x0 + (cols + ((packed >> 8) + 0.5) / MEAN_LEVELS) * g.delta
        y = g.y0 + (rows + ((packed & 0xFF) + 0.5) / MEAN_LEVELS) * g.delta
        return x.astype(np.float64), y.astype(np.float64)

    def _refresh_field(self, part: IntArray, r: IntArray, c: IntArray) -> None:
        """Recompute the kernel field around tile-grid cells that may have lost occupancy."""
        g = self.geometry
        k = len(self._offsets)
        part, r, c = part.astype(np.int64), r.astype(np.int64), c.astype(np.int64)
        ar = (r[:, None] + self._offsets[None, :, 0]).reshape(-1)
        ac = (c[:, None] + self._offsets[None, :, 1]).reshape(-1)
        ap = np.repeat(part, k)
        r0, r1 = self.row_off, self.row_off + g.rows
        c0, c1 = self.col_off, self.col_off + g.cols
        ok = (ar >= r0) & (ar < r1) & (ac >= c0) & (ac < c1)
        big_r, big_c = self.tile_rows * self.tile, self.tile_cols * self.tile
        affected = np.unique((ap[ok] * big_r + ar[ok]) * big_c + ac[ok])
        ap, rest = np.divmod(affected, big_r * big_c)
        ar, ac = np.divmod(rest, big_c)
        # Kernel neighbours of a flipped cell may lie in tiles that no ray touched.
        self._unshare(np.unique(self._tile_keys(ap, ar, ac)))
        table = self.table.reshape(-1)
        flat = self.data.reshape(-1)
        code = np.zeros(len(affected), dtype=np.uint8)
        with_mask = "nmask" in self.layers
        mask = np.zeros(len(affected), dtype=np.uint16)
        for (dr, dc), value in zip(self._offsets, self._offset_code, strict=True):
            nr, nc = ar + dr, ac + dc
            inside = (nr >= r0) & (nr < r1) & (nc >= c0) & (nc < c1)
            idx = self._pool_index(table[self._tile_keys(ap, nr, nc)], nr, nc)
            occ = inside & (flat[idx] > self.occ_threshold)
            np.maximum(code, np.where(occ, value, 0).astype(np.uint8), out=code)
            if with_mask:
                mask |= occ.astype(np.uint16) << np.uint16(int(value) - 1)
        idx = self._pool_index(table[self._tile_keys(ap, ar, ac)], ar, ac)
        self.field.reshape(-1)[idx] = code
        if with_mask:
            self.nmask.reshape(-1)[idx] = mask


def occupancy_from_logodds(lo: NDArray[np.float32], occ_threshold: float = 0.0) -> NDArray[np.int8]:
    out = np.full(lo.shape, UNKNOWN, dtype=np.int8)
    out[lo < 0] = FREE
    out[(lo > occ_threshold)] = OCCUPIED
    return out


def _border_band(r0: int, c0: int, rows: int, cols: int, k: int) -> tuple[IntArray, IntArray]:
    """Cells of the ``rows`` x ``cols`` block at (r0, c0) within ``k`` of its edge, each
    once: the top and bottom strips in full, the left and right strips between them."""
    k_r, k_c = min(k, rows), min(k, cols)
    top = np.arange(r0, r0 + k_r)
    bottom = np.arange(max(r0 + k_r, r0 + rows - k_r), r0 + rows)
    middle = np.arange(r0 + k_r, max(r0 + k_r, r0 + rows - k_r))
    sides = np.concatenate([np.arange(c0, c0 + k_c),
                            np.arange(max(c0 + k_c, c0 + cols - k_c), c0 + cols)])
    full_rows = np.concatenate([top, bottom])
    all_cols = np.arange(c0, c0 + cols)
    br = np.concatenate([np.repeat(full_rows, cols), np.repeat(middle, len(sides))])
    bc = np.concatenate([np.tile(all_cols, len(full_rows)), np.tile(sides, len(middle))])
    return br.astype(np.int64), bc.astype(np.int64)
