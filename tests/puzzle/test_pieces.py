from __future__ import annotations

import numpy as np
import pytest

from agents.puzzle.errors import PuzzleInputError
from agents.puzzle.pieces import as_float_image, assemble, cut, make_puzzle


def test_cut_then_assemble_gives_the_image_back() -> None:
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, size=(12, 16, 3), dtype=np.uint8)
    pieces, rows, cols = cut(image, 4)
    assert (rows, cols) == (3, 4)
    assert pieces.shape == (12, 4, 4, 3)
    np.testing.assert_array_equal(pieces[5], image[4:8, 4:8].astype(np.float32))
    np.testing.assert_array_equal(assemble(pieces, rows, cols), image.astype(np.float32))


def test_sides_that_are_not_multiples_are_cropped_with_a_warning() -> None:
    image = np.zeros((13, 17), dtype=np.uint8)
    with pytest.warns(UserWarning, match="cropped to 16x12"):
        pieces, rows, cols = cut(image, 4)
    assert (rows, cols, pieces.shape[-1]) == (3, 4, 1)


def test_sixteen_bit_and_grey_images_are_on_the_8_bit_scale() -> None:
    image = np.full((8, 8), 65535, dtype=np.uint16)
    assert float(as_float_image(image).max()) == pytest.approx(255.0)
    assert as_float_image(image).shape == (8, 8, 1)


@pytest.mark.parametrize(
    ("shape", "size", "message"),
    [
        ((40, 40, 3), 1, "at least 2 px"),
        ((40, 30, 3), 20, "at least 2x2"),
        ((4, 4, 2), 2, "grey or RGB"),
    ],
)
def test_bad_input_is_rejected_with_a_reason(
    shape: tuple[int, ...], size: int, message: str
) -> None:
    with pytest.raises(PuzzleInputError, match=message):
        cut(np.zeros(shape, dtype=np.uint8), size)


def test_shuffled_pieces_are_turned_originals_and_the_shuffle_is_seeded() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, size=(12, 12, 3), dtype=np.uint8)
    original, _, _ = cut(image, 4)
    puzzle = make_puzzle(image, 4, seed=7)
    for k in range(puzzle.n_pieces):
        expected = np.rot90(original[puzzle.origin[k]], int(puzzle.turns[k]))
        np.testing.assert_array_equal(puzzle.pieces[k], expected)
    again = make_puzzle(image, 4, seed=7)
    np.testing.assert_array_equal(again.origin, puzzle.origin)
    np.testing.assert_array_equal(again.turns, puzzle.turns)
    other = make_puzzle(image, 4, seed=8)
    assert not np.array_equal(other.origin, puzzle.origin)
    assert sorted(puzzle.origin.tolist()) == list(range(9))
