"""The one cluster renderer (`tile_layout`: the viewer's cluster images and, through
`render_layout`, the puzzle agent's and `jisa inspect`'s) against drawing the pieces
one after the other, on float and uint8, grey and colour pieces, every turn and
layouts where two rows name one cell; and the layout helpers the viewer and `jisa
inspect` share."""

from __future__ import annotations

import numpy as np
import pytest

from agents.puzzle.render import (
    cluster_layout,
    render_grid,
    render_layout,
    solution_layout,
    tile_layout,
    to_uint8,
)


def _one_by_one(pieces: np.ndarray, layout: np.ndarray, background: float, dtype: type
                ) -> np.ndarray:
    p = pieces.shape[1]
    h, w = int(layout[:, 1].max()) + 1, int(layout[:, 2].max()) + 1
    canvas = np.full((h * p, w * p, pieces.shape[3]), background, dtype=dtype)
    for piece, y, x, t in layout.tolist():
        canvas[y * p:(y + 1) * p, x * p:(x + 1) * p] = np.rot90(pieces[piece], t)
    return canvas


@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("dtype", [np.uint8, np.float64])
def test_tile_layout_draws_what_one_piece_after_the_other_draws(channels: int,
                                                                dtype: type) -> None:
    rng = np.random.default_rng(channels)
    pieces = rng.integers(0, 256, size=(9, 4, 4, channels)).astype(dtype)
    if dtype is np.float64:
        pieces += rng.random(pieces.shape)  # fractions: the rounding must match too
    for _ in range(20):
        n = int(rng.integers(1, 12))
        # a 3 x 3 board: rows often share a cell, and then the later one shows
        layout = np.column_stack([rng.integers(0, 9, n), rng.integers(0, 3, n),
                                  rng.integers(0, 3, n), rng.integers(-1, 6, n)])
        got = tile_layout(pieces, layout)
        assert got.dtype == pieces.dtype
        np.testing.assert_array_equal(got, _one_by_one(pieces, layout, 0, dtype))
        np.testing.assert_array_equal(render_layout(pieces, layout, 7), to_uint8(
            _one_by_one(pieces, layout, 7.0, np.float32)))


def test_layout_helpers() -> None:
    forest = np.array([[0, 3, 5, 7, 1], [2, 4, -1, 0, 0], [2, 5, -1, 1, 2], [0, 6, 5, 8, 3]],
                      np.int32)
    assert cluster_layout(forest, 2).tolist() == [[4, 0, 0, 0], [5, 0, 1, 2]]
    assert cluster_layout(forest, 0).tolist() == [[3, 0, 0, 1], [6, 0, 1, 3]]
    grid = np.array([[2, -1], [0, 1]])
    turns = np.array([[1, 0], [0, 3]])
    assert solution_layout(grid, turns).tolist() == [[2, 0, 0, 1], [0, 1, 0, 0],
                                                     [1, 1, 1, 3]]
    pieces = np.arange(3 * 2 * 2 * 3, dtype=np.float64).reshape(3, 2, 2, 3)
    img = render_grid(pieces, grid, turns)
    assert img.shape == (4, 4, 3) and (img[:2, 2:] == 0).all()
    np.testing.assert_array_equal(img[2:, 2:], np.rot90(pieces[1], 3).astype(np.uint8))
