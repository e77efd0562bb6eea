"""Cutting an image into square pieces, and the shuffled puzzle the solver sees.

Conventions used by every module of the puzzle agent:

* An image is a float32 array ``(H, W, C)`` with values on the 0..255 scale
  (16-bit inputs are scaled by 1/257), ``C`` = 1 (grey) or 3 (RGB).
* Pieces are numbered row-major in the original image ("original index").
* A rotation is a number of 90-degree counter-clockwise quarter turns, exactly
  as ``numpy.rot90(piece, k)`` applies them to the first two axes.
* Sides of a piece in its own frame are numbered counter-clockwise,
  0 = top, 1 = left, 2 = bottom, 3 = right, so that turning a piece by ``k``
  quarter turns moves its side ``s`` to side ``(s + k) % 4``.

The solver is only given :attr:`Puzzle.pieces` (shuffled and rotated), the
piece size and the number of rows and columns of the final image; the ground
truth (:attr:`Puzzle.origin`, :attr:`Puzzle.turns`) is kept for the metrics.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.errors import PuzzleInputError

FloatArray = NDArray[np.float32]
IntArray = NDArray[np.int64]

#: The smallest piece side that still has an inner pixel column for gradients.
MIN_PIECE_SIZE = 2


def as_float_image(image: NDArray[np.generic]) -> FloatArray:
    """Return ``image`` as float32 ``(H, W, C)`` on the 0..255 scale.

    Accepts ``(H, W)`` grey or ``(H, W, C)`` with C in 1, 3, 4 (alpha is dropped),
    with dtype bool, uint8, uint16 or float (assumed 0..1 if its maximum is <= 1).
    """
    arr = np.asarray(image)
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[2] not in (1, 3, 4):
        raise PuzzleInputError(f"expected a grey or RGB image, got an array of shape {arr.shape}")
    if arr.shape[2] == 4:
        arr = arr[:, :, :3]
    if arr.dtype == np.bool_:
        out = arr.astype(np.float32) * 255.0
    elif arr.dtype == np.uint8:
        out = arr.astype(np.float32)
    elif arr.dtype == np.uint16:
        out = arr.astype(np.float32) / 257.0
    elif np.issubdtype(arr.dtype, np.floating):
        out = arr.astype(np.float32)
        if out.size and float(np.nanmax(out)) <= 1.0:
            out = out * 255.0
    elif np.issubdtype(arr.dtype, np.integer):
        out = np.clip(arr, 0, 255).astype(np.float32)
    else:
        raise PuzzleInputError(f"unsupported image dtype {arr.dtype}")
    if not np.all(np.isfinite(out)):
        raise PuzzleInputError("image contains NaN or infinite values")
    return np.ascontiguousarray(out)


def grid_shape(height: int, width: int, piece_size: int) -> tuple[int, int]:
    """Rows and columns of ``piece_size`` pieces that fit in ``height`` x ``width``."""
    if piece_size < MIN_PIECE_SIZE:
        raise PuzzleInputError(f"piece size must be at least {MIN_PIECE_SIZE} px, got {piece_size}")
    rows, cols = height // piece_size, width // piece_size
    if rows < 2 or cols < 2:
        raise PuzzleInputError(
            f"an image of {width}x{height} px gives {cols}x{rows} pieces of {piece_size} px;"
            " at least 2x2 pieces are needed"
        )
    return rows, cols


def cut(image: NDArray[np.generic], piece_size: int) -> tuple[FloatArray, int, int]:
    """Cut ``image`` into square pieces, row-major.

    Returns ``(pieces, rows, cols)`` with ``pieces`` of shape ``(rows*cols, P, P, C)``.
    Sides that are not multiples of ``piece_size`` are cropped (bottom and right)
    with a :class:`UserWarning`.
    """
    img = as_float_image(image)
    h, w = img.shape[:2]
    rows, cols = grid_shape(h, w, piece_size)
    if rows * piece_size != h or cols * piece_size != w:
        warnings.warn(
            f"image of {w}x{h} px cropped to {cols * piece_size}x{rows * piece_size} px"
            f" ({cols}x{rows} pieces of {piece_size} px)",
            UserWarning,
            stacklevel=2,
        )
    p = piece_size
    crop = img[: rows * p, : cols * p]
    pieces = (
        crop.reshape(rows, p, cols, p, -1).transpose(0, 2, 1, 3, 4).reshape(rows * cols, p, p, -1)
    )
    return np.ascontiguousarray(pieces), rows, cols


def assemble(pieces: FloatArray, rows: int, cols: int) -> FloatArray:
    """Inverse of :func:`cut`: tile ``rows*cols`` row-major pieces into an image."""
    n, p, _, c = pieces.shape
    if n != rows * cols:
        raise ValueError(f"{n} pieces do not tile {rows}x{cols}")
    return (
        pieces.reshape(rows, cols, p, p, c).transpose(0, 2, 1, 3, 4).reshape(rows * p, cols * p, c)
    )


@dataclass(frozen=True)
class Puzzle:
    """A shuffled puzzle and its ground truth.

    ``pieces[k] == numpy.rot90(original[origin[k]], turns[k])``: shuffled piece ``k``
    is original piece ``origin[k]`` turned by ``turns[k]`` quarter turns.
    """

    pieces: FloatArray
    rows: int
    cols: int
    origin: IntArray
    turns: IntArray

    @property
    def n_pieces(self) -> int:
        return int(self.pieces.shape[0])

    @property
    def piece_size(self) -> int:
        return int(self.pieces.shape[1])


def make_puzzle(
    image: NDArray[np.generic], piece_size: int, seed: int, *, rotate: bool = True
) -> Puzzle:
    """Cut ``image``, shuffle the pieces and turn each by a random quarter-turn count.

    All randomness comes from ``numpy.random.default_rng(seed)``.
    """
    if seed < 0:
        raise PuzzleInputError(f"the seed must be a non-negative integer, got {seed}")
    original, rows, cols = cut(image, piece_size)
    rng = np.random.default_rng(seed)
    n = original.shape[0]
    origin: IntArray = np.asarray(rng.permutation(n), dtype=np.int64)
    turns: IntArray = np.zeros(n, dtype=np.int64)
    if rotate:
        turns = np.asarray(rng.integers(0, 4, size=n), dtype=np.int64)
    shuffled = np.empty_like(original)
    for t in range(4):
        picked = turns == t
        shuffled[picked] = np.rot90(original[origin[picked]], t, axes=(1, 2))
    return Puzzle(shuffled, rows, cols, origin, turns)


def oriented(pieces: FloatArray, piece: int, turns: int) -> FloatArray:
    """Pixels of ``piece`` as it shows with ``turns`` quarter turns (e.g. for an SC metric)."""
    return np.ascontiguousarray(np.rot90(pieces[piece], turns))


def piece_looks(pieces: NDArray[np.generic]) -> NDArray[np.int64]:
    """``looks[k, t]``: an id of the pixels piece ``k`` shows with ``t`` quarter turns;
    equal ids mean pixel-identical (flat or repeated content). Ids are assigned in order
    of first appearance, so they depend on the pieces only."""
    n = len(pieces)
    ids: dict[bytes, int] = {}
    out = np.empty((n, 4), dtype=np.int64)
    for k in range(n):
        for t in range(4):
            key = np.ascontiguousarray(np.rot90(pieces[k], t)).tobytes()
            out[k, t] = ids.setdefault(key, len(ids))
    return out
