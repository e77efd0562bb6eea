from __future__ import annotations

import numpy as np

from agents.puzzle.entropy import (
    LEVELS,
    MAX_ENTROPY,
    edge_entropy,
    glcm,
    glcm_entropy,
    piece_entropies,
    quantise,
)


def test_flat_piece_has_zero_entropy() -> None:
    assert glcm_entropy(np.full((8, 8, 3), 100.0), True) == 0.0


def test_two_level_stripes_by_direction() -> None:
    # Vertical stripes: horizontal neighbours always differ, vertical ones never.
    stripes = np.zeros((8, 8))
    stripes[:, ::2] = 255
    assert glcm_entropy(stripes, horizontal=False) == 1.0  # two equal diagonal cells
    assert glcm_entropy(stripes, horizontal=True) == 1.0  # (0,15) and (15,0), symmetric
    m = glcm(quantise(stripes), horizontal=True)
    assert m[0, LEVELS - 1] == m[LEVELS - 1, 0] == 0.5


def test_hand_computed_glcm() -> None:
    img = np.array([[0, 0, 255], [0, 255, 255]], float)  # levels 0 and 15
    m = glcm(quantise(img), horizontal=True)
    # pairs (0,0), (0,15), (0,15), (15,15), counted both ways: 8 entries
    assert m[0, 0] == 2 / 8 and m[0, 15] == 2 / 8 and m[15, 0] == 2 / 8 and m[15, 15] == 2 / 8
    assert glcm_entropy(img, True) == 2.0


def test_vectorised_matches_scalar_and_is_bounded() -> None:
    rng = np.random.default_rng(1)
    pieces = rng.uniform(0, 255, size=(6, 12, 12, 3)).astype(np.float32)
    pieces[2] = 7.0
    e = piece_entropies(pieces)
    for k in range(6):
        assert np.isclose(e[k, 0], glcm_entropy(pieces[k], True))
        assert np.isclose(e[k, 1], glcm_entropy(pieces[k], False))
    assert e[2].tolist() == [0.0, 0.0] and (e <= MAX_ENTROPY).all()
    assert edge_entropy(e, 1, side=1) == e[1, 0] and edge_entropy(e, 1, side=0) == e[1, 1]
