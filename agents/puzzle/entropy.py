"""The SC metric of the puzzle agent: GLCM entropy of a piece (paper: "Self-confidence
interaction handler"; Haralick's grey-level co-occurrence matrix).

Grey levels are quantised to `LEVELS` = 16 equal bins over 0..255 (ITU-R BT.601 luma
for colour pieces); pairs of pixels at distance 1 are counted along the direction of
the boundary being judged, symmetrically: angle 0 (horizontal neighbours) for a piece
joined on its left or right side, 90 degrees (vertical neighbours) for top or bottom,
in the piece's orientation in the cluster. `entropy = -sum P log2 P` of the normalised
matrix, in bits: 0 for a flat piece, at most log2(16 * 16) = 8. A flat, texture-poor
piece has little to match on, so a low entropy means low confidence in its merge.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

LEVELS = 16
MAX_ENTROPY = float(np.log2(LEVELS * LEVELS))


def quantise(piece: NDArray[np.floating] | NDArray[np.integer]) -> NDArray[np.int64]:
    """(P, P) or (P, P, C) on the 0..255 scale -> (P, P) levels 0..LEVELS-1."""
    arr = np.asarray(piece, dtype=np.float64)
    if arr.ndim == 3:
        arr = arr[..., 0] if arr.shape[2] == 1 else \
            arr[..., :3] @ np.array([0.299, 0.587, 0.114])
    return np.clip((arr * (LEVELS / 256.0)).astype(np.int64), 0, LEVELS - 1)


def glcm(levels: NDArray[np.int64], horizontal: bool) -> NDArray[np.float64]:
    """Symmetric, normalised co-occurrence matrix at distance 1."""
    if horizontal:
        a, b = levels[:, :-1].ravel(), levels[:, 1:].ravel()
    else:
        a, b = levels[:-1, :].ravel(), levels[1:, :].ravel()
    counts = np.bincount(a * LEVELS + b, minlength=LEVELS * LEVELS) + \
        np.bincount(b * LEVELS + a, minlength=LEVELS * LEVELS)
    m = counts.reshape(LEVELS, LEVELS).astype(np.float64)
    total = m.sum()
    return m / total if total else m


def glcm_entropy(piece: NDArray[np.floating] | NDArray[np.integer], horizontal: bool) -> float:
    p = glcm(quantise(piece), horizontal)
    nz = p[p > 0]
    return float(-(nz * np.log2(nz)).sum())


def piece_entropies(pieces: NDArray[np.floating]) -> NDArray[np.float64]:
    """Entropy of every piece in both directions of its own frame: (N, 2), column 0 for
    horizontal pairs, column 1 for vertical. Turning a piece a quarter turn swaps the
    two, so these cover every orientation."""
    n = pieces.shape[0]
    q = np.stack([quantise(p) for p in pieces]) if n else np.zeros((0, 1, 1), np.int64)
    out = np.zeros((n, 2))
    for col, horizontal in ((0, True), (1, False)):
        if horizontal:
            a, b = q[:, :, :-1].reshape(n, -1), q[:, :, 1:].reshape(n, -1)
        else:
            a, b = q[:, :-1, :].reshape(n, -1), q[:, 1:, :].reshape(n, -1)
        idx = np.concatenate([a * LEVELS + b, b * LEVELS + a], axis=1)
        rows = np.repeat(np.arange(n), idx.shape[1])
        counts = np.zeros((n, LEVELS * LEVELS))
        np.add.at(counts, (rows, idx.ravel()), 1.0)
        p = counts / counts.sum(axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[:, col] = np.maximum(-np.where(p > 0, p * np.log2(p), 0.0).sum(axis=1), 0.0)
    return out


def edge_entropy(entropies: NDArray[np.float64], piece: int, side: int) -> float:
    """Entropy of `piece` for a boundary on side `side` of its own frame (0 top, 1 left,
    2 bottom, 3 right): pairs across a left/right boundary are horizontal neighbours
    (angle 0), across a top/bottom boundary vertical ones (90 degrees)."""
    return float(entropies[piece, 0 if side in (1, 3) else 1])
