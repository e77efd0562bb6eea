"""Images of clusters and solutions, for the viewer and the CLI (numpy only, no I/O)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.pieces import FloatArray

IntArray = NDArray[np.int64]
UInt8Array = NDArray[np.uint8]


def to_uint8(image: FloatArray) -> UInt8Array:
    """0..255 float image to uint8 RGB ``(H, W, 3)`` (grey is repeated on 3 channels)."""
    out = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    if out.shape[2] == 1:
        out = np.repeat(out, 3, axis=2)
    return out


def render_layout(pieces: FloatArray, layout: IntArray, background: int = 0) -> UInt8Array:
    """Draw layout rows ``(piece, y, x, turns)`` (y, x >= 0) as a uint8 RGB image."""
    p = pieces.shape[1]
    if len(layout) == 0:
        return np.full((p, p, 3), background, dtype=np.uint8)
    h = int(layout[:, 1].max()) + 1
    w = int(layout[:, 2].max()) + 1
    canvas = np.full((h * p, w * p, pieces.shape[3]), float(background), dtype=np.float32)
    for piece, y, x, t in layout.tolist():
        canvas[y * p : (y + 1) * p, x * p : (x + 1) * p] = np.rot90(pieces[piece], t)
    return to_uint8(canvas)


def render_grid(
    pieces: FloatArray, grid: IntArray, turns: IntArray, background: int = 0
) -> UInt8Array:
    """Draw a ``rows x cols`` solution grid of piece ids (-1 empty) and their turns."""
    ys, xs = np.nonzero(grid >= 0)
    layout = np.stack([grid[ys, xs], ys, xs, turns[ys, xs]], axis=1).astype(np.int64)
    rows, cols = grid.shape
    p = pieces.shape[1]
    img = np.full((rows * p, cols * p, 3), background, dtype=np.uint8)
    if len(layout):
        drawn = render_layout(pieces, layout, background)
        img[: drawn.shape[0], : drawn.shape[1]] = drawn
    return img
