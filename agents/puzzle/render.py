"""Images of clusters and solutions, for the viewer and the CLI (numpy only, no I/O)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import DTypeLike, NDArray

from agents.puzzle.pieces import FloatArray

IntArray = NDArray[np.int64]
UInt8Array = NDArray[np.uint8]


def to_uint8(image: FloatArray) -> UInt8Array:
    """0..255 float image to uint8 RGB ``(H, W, 3)`` (grey is repeated on 3 channels)."""
    out = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    if out.shape[2] == 1:
        out = np.repeat(out, 3, axis=2)
    return out


def tile_layout(pieces: NDArray[Any], layout: IntArray, background: float = 0,
                dtype: DTypeLike | None = None) -> NDArray[Any]:
    """The pieces laid out by rows ``(piece, y, x, turns)`` (y, x >= 0) on one canvas of
    ``dtype`` (default: the pieces') with the pieces' channels; where two rows name one
    cell the later one shows. (One slice copy per piece: faster than gathering all
    pieces with fancy indexing, measured up to 600 pieces.)"""
    p, channels = pieces.shape[1], pieces.shape[3]
    kind = pieces.dtype if dtype is None else dtype
    if len(layout) == 0:
        return np.full((p, p, channels), background, dtype=kind)
    h = int(layout[:, 1].max()) + 1
    w = int(layout[:, 2].max()) + 1
    canvas = np.full((h * p, w * p, channels), background, dtype=kind)
    for piece, y, x, t in layout.tolist():
        canvas[y * p : (y + 1) * p, x * p : (x + 1) * p] = np.rot90(pieces[piece], t)
    return canvas


def render_layout(pieces: FloatArray, layout: IntArray, background: int = 0) -> UInt8Array:
    """Draw layout rows ``(piece, y, x, turns)`` (y, x >= 0) as a uint8 RGB image."""
    return to_uint8(tile_layout(pieces, layout, float(background), np.float32))


def cluster_layout(clusters: NDArray[Any], cluster: int) -> IntArray:
    """One cluster's rows ``(piece, y, x, turns)`` out of a forest's rows ``(cluster,
    piece, y, x, turns)`` (as `puzzle.clusters` carries them), moved to y, x >= 0."""
    lay: IntArray = clusters[clusters[:, 0] == cluster][:, 1:].astype(np.int64)
    lay[:, 1] -= lay[:, 1].min()
    lay[:, 2] -= lay[:, 2].min()
    return lay


def solution_layout(grid: IntArray, turns: IntArray) -> IntArray:
    """Layout rows ``(piece, y, x, turns)`` of a solution grid of piece ids (-1 empty)."""
    ys, xs = np.nonzero(grid >= 0)
    out: IntArray = np.stack([grid[ys, xs], ys, xs, turns[ys, xs]], axis=1).astype(np.int64)
    return out


def render_grid(
    pieces: FloatArray, grid: IntArray, turns: IntArray, background: int = 0
) -> UInt8Array:
    """Draw a ``rows x cols`` solution grid of piece ids (-1 empty) and their turns."""
    layout = solution_layout(grid, turns)
    rows, cols = grid.shape
    p = pieces.shape[1]
    img = np.full((rows * p, cols * p, 3), background, dtype=np.uint8)
    if len(layout):
        drawn = render_layout(pieces, layout, background)
        img[: drawn.shape[0], : drawn.shape[1]] = drawn
    return img
