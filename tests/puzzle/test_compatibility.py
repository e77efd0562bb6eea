from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.compatibility import Compatibility, mgc_matrix
from agents.puzzle.pieces import cut

RIGHT, LEFT, TOP, BOTTOM = 3, 1, 0, 2


def naive_mgc(x_i: NDArray[np.float32], x_j: NDArray[np.float32]) -> float:
    """Paper's C_LR(x_i, x_j) for x_j right of x_i, written out pixel row by pixel row."""
    x_i, x_j = x_i.astype(np.float64), x_j.astype(np.float64)
    dummies = np.array(
        [[0, 0, 0], [1, 1, 1], [-1, -1, -1], [0, 0, 1], [0, 1, 0], [1, 0, 0],
         [-1, 0, 0], [0, -1, 0], [0, 0, -1]], dtype=np.float64,
    )  # fmt: skip

    def d(grad_inside: NDArray[np.float64], grad_across: NDArray[np.float64]) -> float:
        mu = grad_inside.mean(axis=0)
        centred = grad_inside - mu
        cov = (centred.T @ centred + dummies.T @ dummies) / (len(grad_inside) + len(dummies) - 1)
        inv = np.linalg.inv(cov)
        return float(sum((g - mu) @ inv @ (g - mu) for g in grad_across))

    d_lr = d(x_i[:, -1] - x_i[:, -2], x_j[:, 0] - x_i[:, -1])
    d_rl = d(x_j[:, 0] - x_j[:, 1], x_i[:, -1] - x_j[:, 0])
    return d_lr + d_rl


def test_vectorised_mgc_equals_the_formula_for_every_configuration(
    photo: NDArray[np.uint8],
) -> None:
    pieces, _, _ = cut(photo[:56, :84], 28)  # 2x3 pieces
    mgc = mgc_matrix(pieces)
    for i, j in [(0, 1), (1, 4), (5, 2)]:
        for side_i in range(4):
            for side_j in range(4):
                # Turn i so side_i faces right and j so side_j faces left.
                x_i = np.rot90(pieces[i], (RIGHT - side_i) % 4)
                x_j = np.rot90(pieces[j], (LEFT - side_j) % 4)
                expected = naive_mgc(x_i, x_j)
                got = float(mgc[4 * i + side_i, 4 * j + side_j])
                assert abs(got - expected) <= 1e-3 * max(1.0, expected), (i, j, side_i, side_j)


def test_mgc_is_symmetric_blocked_identically_and_excludes_own_sides(
    photo: NDArray[np.uint8],
) -> None:
    pieces, _, _ = cut(photo, 28)
    mgc = mgc_matrix(pieces)
    finite = np.isfinite(mgc)
    np.testing.assert_allclose(mgc[finite], mgc.T[finite], rtol=1e-4, atol=1e-2)
    assert np.isinf(mgc[4 * 3 + 1, 4 * 3 + 2])
    np.testing.assert_array_equal(mgc_matrix(pieces, block_bytes=1), mgc)


def test_true_neighbours_score_best_on_a_textured_photograph(photo: NDArray[np.uint8]) -> None:
    pieces, rows, cols = cut(photo, 28)
    compat = Compatibility.from_pieces(pieces)
    hits = total = 0
    for r in range(rows):
        for c in range(cols - 1):
            i, j = r * cols + c, r * cols + c + 1
            hits += int(compat.best[4 * i + RIGHT] == 4 * j + LEFT)
            total += 1
    assert hits / total >= 0.9
    # Normalised by the second-smallest score, a true match is well below 1.
    i, j = 0, 1
    score = compat.normalised(np.array([4 * i + RIGHT]), np.array([4 * j + LEFT]))[0]
    assert score < 1.0


def test_identical_flat_pieces_are_ambiguous_not_certain() -> None:
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, size=(84, 112, 3)).astype(np.uint8)
    image[:28, :56] = 200  # two identical flat pieces side by side
    pieces, _, _ = cut(image, 28)
    compat = Compatibility.from_pieces(pieces)
    e, f = np.array([4 * 0 + RIGHT]), np.array([4 * 1 + LEFT])
    assert compat.mgc[e[0], f[0]] == 0.0
    assert compat.normalised(e, f)[0] == 1.0  # 0 / 0 counts as a tie, not a certainty
    assert not compat.best_buddies(e, f)[0]
    plain = Compatibility.from_pieces(pieces, ambiguous_ties=False)
    assert plain.normalised(e, f)[0] == 0.0  # the paper's plain division ranks it first


def test_nearest_lists_the_best_partners_in_order(photo: NDArray[np.uint8]) -> None:
    pieces, _, _ = cut(photo, 28)
    compat = Compatibility.from_pieces(pieces)
    e, f = compat.nearest(3)
    assert len(e) == 3 * compat.mgc.shape[0]
    first = f.reshape(-1, 3)[:, 0]
    np.testing.assert_array_equal(first, compat.best)
    rows = compat.mgc[e, f].reshape(-1, 3)
    assert np.all(np.diff(rows, axis=1) >= 0)
    _, f2 = compat.nearest(2, start=3)
    assert not np.intersect1d(f.reshape(-1, 3)[7], f2.reshape(-1, 2)[7]).size
