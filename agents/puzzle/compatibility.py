"""Pairwise compatibility: the Mahalanobis Gradient Compatibility (MGC).

Paper, "Pairwise Compatibility" (after Gallagher 2012). For piece ``x_i`` with
``x_j`` on its right, the gradients across the boundary are compared with the
distribution of the gradients just inside ``x_i``'s right edge:

    D_LR(i, j) = sum_p (G_ijLR(p) - mu_iL) S_iL^-1 (G_ijLR(p) - mu_iL)^T
    C_LR(i, j) = D_LR(i, j) + D_RL(j, i)

and every score is then divided by the second-smallest score of the same edge.

Edge sides. Each piece side is an "edge side" ``e = 4 * piece + side`` (sides as
in :mod:`agents.puzzle.pieces`). Pairing side ``a`` of piece ``i`` with side
``b`` of piece ``j`` fixes the relative position *and* rotation of the two pieces,
so the 16 side pairs of two pieces are exactly the paper's "every side and all
4 rotations". ``mgc[e, f]`` is the symmetric ``C`` of the pairing ``e`` with ``f``.

Vectorisation. Reading each side as the right edge of the piece turned so that
it faces right, the mean and covariance of the outward gradient belong to the
edge side alone. Expanding the quadratic form,

    D(e, f) = <S_e^-1, sum_p y_f y_f^T> - 2 <S_e^-1 a_e, y_f> + <a_e, S_e^-1 a_e>

with ``a_e = x_e + mu_e`` (predicted neighbour pixels) and ``y_f`` the boundary
pixels of ``f`` read in ``e``'s order. Hence ``D = A @ B.T`` for per-edge-side
feature rows A, B, and ``C = D + D.T = [A, B] @ [B, A].T``: one matrix product,
computed in row blocks so memory stays bounded by the float32 result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.pieces import FloatArray

Float64Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Bytes of float64 scratch per row block of the compatibility product.
BLOCK_BYTES = 128 * 1024 * 1024

#: Best partners kept per edge side for the TBR's candidate edges. Clusters that cannot
#: merge through any of them are left to trimming and filling.
PARTNERS = 64


def mgc_bytes(n_pieces: int) -> int:
    """Memory the float32 MGC matrix of ``n_pieces`` pieces takes."""
    return 4 * (4 * n_pieces) ** 2


def side_strips(pieces: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Boundary and inner pixel columns of every edge side.

    For edge side ``e = 4*i + s`` the piece is turned so that side ``s`` faces right;
    ``outer[e]`` is its last pixel column and ``inner[e]`` the one before, top to
    bottom. Shapes ``(4N, P, C)``.
    """
    n, p, _, c = pieces.shape
    outer = np.empty((n, 4, p, c), dtype=np.float32)
    inner = np.empty((n, 4, p, c), dtype=np.float32)
    for side in range(4):
        turned = np.rot90(pieces, (3 - side) % 4, axes=(1, 2))
        outer[:, side] = turned[:, :, -1]
        inner[:, side] = turned[:, :, -2]
    return outer.reshape(4 * n, p, c), inner.reshape(4 * n, p, c)


def _gallagher_dummy_scatter(channels: int) -> Float64Array:
    """Scatter matrix of Gallagher's dummy gradients (0, +-1 on all channels, +-unit)."""
    ones = np.ones((channels, channels))
    return 2.0 * ones + 2.0 * np.eye(channels) if channels > 1 else np.array([[4.0]])


def _features(pieces: FloatArray) -> tuple[Float64Array, Float64Array]:
    """Per-edge-side feature rows ``A`` (left role) and ``B`` (right role) with D = A @ B.T."""
    outer32, inner32 = side_strips(pieces)
    # Centring the intensities leaves every difference unchanged and keeps the
    # expanded quadratic form well conditioned.
    outer = outer32.astype(np.float64) - 127.5
    inner = inner32.astype(np.float64) - 127.5
    n_edges, p, c = outer.shape
    grad = outer - inner  # outward gradient at the edge, (E, P, C)
    mu = grad.mean(axis=1)  # (E, C)
    centred = grad - mu[:, None, :]
    scatter = np.einsum("epc,epd->ecd", centred, centred)
    dummies = _gallagher_dummy_scatter(c)
    n_dummies = 1 + 2 + 2 * c if c > 1 else 3
    cov = (scatter + dummies[None]) / float(p + n_dummies - 1)
    s_inv = np.linalg.inv(cov)  # (E, C, C)
    predicted = outer + mu[:, None, :]  # a_e: the neighbour's pixels if the gradient continues
    weighted = np.einsum("ecd,epd->epc", s_inv, predicted)
    const = np.einsum("epc,epc->e", predicted, weighted)
    y = outer[:, ::-1, :]  # the same edge side read as the *right* piece of a pair
    y_scatter = np.einsum("epc,epd->ecd", y, y)
    a = np.concatenate(
        [s_inv.reshape(n_edges, c * c), -2.0 * weighted.reshape(n_edges, p * c), const[:, None]],
        axis=1,
    )
    b = np.concatenate(
        [y_scatter.reshape(n_edges, c * c), y.reshape(n_edges, p * c), np.ones((n_edges, 1))],
        axis=1,
    )
    return a, b


def mgc_matrix(pieces: FloatArray, block_bytes: int = BLOCK_BYTES) -> FloatArray:
    """Symmetric MGC ``C`` of every pair of edge sides, float32 ``(4N, 4N)``.

    Pairs of sides of the same piece are ``inf``.
    """
    a, b = _features(pieces)
    left = np.concatenate([a, b], axis=1)
    right = np.concatenate([b, a], axis=1)
    n_edges = left.shape[0]
    out = np.empty((n_edges, n_edges), dtype=np.float32)
    step = max(4, (block_bytes // (8 * n_edges)) // 4 * 4)
    right_t = np.ascontiguousarray(right.T)
    for start in range(0, n_edges, step):
        stop = min(n_edges, start + step)
        block = left[start:stop] @ right_t
        np.maximum(block, 0.0, out=block)
        out[start:stop] = block
        # Blocks are multiples of 4 rows, so a piece's 4 sides are in one block.
        for side in range(4):
            rows = np.arange(start, stop)
            out[rows, (rows // 4) * 4 + side] = np.inf
    return out


@dataclass(frozen=True)
class Compatibility:
    """MGC scores of a puzzle with the paper's second-smallest normalisation.

    ``mgc[e, f]`` is the raw symmetric score; ``second[e]`` the second-smallest
    score of edge side ``e``; the normalised score of the pairing is
    ``(mgc[e, f] + delta) / (max(second[e], second[f]) + delta)``, i.e. the smaller
    of the two directed normalised scores ``C'(e, f)`` and ``C'(f, e)``, with a
    tiny ``delta`` so that ties at 0 count as ambiguous (ratio 1).
    """

    mgc: FloatArray
    second: FloatArray
    best: IntArray
    delta: np.float32
    #: ``ranked[e]``: the ``partners`` best partners of edge side ``e``, best first.
    ranked: NDArray[np.int32]

    @property
    def n_pieces(self) -> int:
        return int(self.mgc.shape[0] // 4)

    @classmethod
    def from_pieces(
        cls,
        pieces: FloatArray,
        block_bytes: int = BLOCK_BYTES,
        *,
        ambiguous_ties: bool = True,
        partners: int = PARTNERS,
    ) -> Compatibility:
        """Score all pairs. ``ambiguous_ties=False`` is the paper's plain division (for
        comparison): exact 0 / 0 ties then rank as the most certain matches."""
        mgc = mgc_matrix(pieces, block_bytes)
        n_edges = mgc.shape[0]
        k = max(2, min(partners, n_edges - 4))
        ranked = np.empty((n_edges, k), dtype=np.int32)
        step = max(1, block_bytes // (8 * n_edges))
        for start in range(0, n_edges, step):
            block = mgc[start : start + step]
            part = np.argpartition(block, k - 1, axis=1)[:, :k]
            vals = np.take_along_axis(block, part, axis=1)
            # Rank by (score, partner index) so that ties are broken deterministically.
            order = np.lexsort((part, vals), axis=1)
            ranked[start : start + step] = np.take_along_axis(part, order, axis=1)
        rows = np.arange(n_edges)
        best = ranked[:, 0].astype(np.int64)
        second = np.asarray(mgc[rows, ranked[:, 1]], dtype=np.float32)
        # Perfectly flat edges (saturated or constant pieces) score exactly 0 against each
        # other, so their second-smallest score is 0 too. They are ambiguous, not certain:
        # ``delta`` (far below any real score) makes 0 / 0 a ratio of 1.
        delta = np.float32(max(1e-6, float(np.median(second)) * 1e-3))
        if not ambiguous_ties:
            return cls(mgc, np.maximum(second, delta * 1e-3), best, np.float32(0.0), ranked)
        return cls(mgc, second, best, delta, ranked)

    def normalised(self, e: IntArray, f: IntArray) -> FloatArray:
        """Normalised score of the pairings ``(e[k], f[k])``."""
        d = self.delta
        return np.asarray(
            (self.mgc[e, f] + d) / (np.maximum(self.second[e], self.second[f]) + d),
            dtype=np.float32,
        )

    def best_buddies(self, e: IntArray, f: IntArray) -> NDArray[np.bool_]:
        """Whether each pairing is a best-buddy pair: each side the other's *unique* best match
        (a tie with the second-best, as between identical flat pieces, is no best buddy)."""
        mutual = (self.best[e] == f) & (self.best[f] == e)
        if self.delta == 0:
            return np.asarray(mutual)
        return np.asarray(mutual & (self.normalised(e, f) < 1.0))

    def nearest(self, k: int, start: int = 0) -> tuple[IntArray, IntArray]:
        """For every edge side ``e`` its ``start``-th to ``start+k-1``-th best partners
        (at most the ``partners`` kept when scoring).

        Returns the pairings as two flat arrays ``(e, f)`` (directed, not de-duplicated).
        """
        stop = min(start + k, self.ranked.shape[1])
        if stop <= start:
            empty = np.empty(0, dtype=np.int64)
            return empty, empty
        f = self.ranked[:, start:stop].astype(np.int64)
        e = np.repeat(np.arange(f.shape[0], dtype=np.int64), stop - start)
        return e, f.reshape(-1)
