"""The simulated supervisor's ground-truth judgements."""

from __future__ import annotations

import numpy as np

from agents.puzzle.pieces import make_puzzle
from agents.puzzle.tbr import turn_coords
from agents.supervisor.puzzle_judge import Truth


def _image() -> np.ndarray:  # 4x6 pieces of 4 px, every piece distinct but two flat ones
    rng = np.random.default_rng(3)
    img = rng.integers(0, 255, size=(16, 24, 3)).astype(np.uint8)
    img[0:4, 0:4] = 10
    img[0:4, 4:8] = 10  # pieces 0 and 1 are pixel-identical and symmetric
    return img


def _true_layout(truth: Truth, q: int, shift: tuple[int, int] = (5, 7)) -> np.ndarray:
    rows = []
    for k in range(len(truth.origin)):
        r, c = divmod(int(truth.origin[k]), truth.cols)
        y, x = turn_coords(r, c, q)
        rows.append((k, y + shift[0], x + shift[1], (q - int(truth.turns[k])) % 4))
    return np.array(rows)


def test_a_correct_assembly_is_judged_correct_in_any_rotation() -> None:
    pz = make_puzzle(_image(), 4, seed=1)
    truth = Truth.with_pieces(pz.rows, pz.cols, pz.origin, pz.turns,
                              np.clip(pz.pieces, 0, 255).astype(np.uint8))
    for q in range(4):
        layout = _true_layout(truth, q)
        assert truth.misplaced(layout) == []
        assert all(truth.pair_correct(layout, a, a + 1) for a in range(len(layout) - 1))
        frame = truth.best_frame(layout)
        assert frame["turns"] == q % 2
        ys, xs = layout[:, 1], layout[:, 2]
        assert (frame["y"], frame["x"]) == (ys.min(), xs.min())


def test_a_misplaced_piece_is_found_but_look_alikes_are_not_blamed() -> None:
    pz = make_puzzle(_image(), 4, seed=1)
    pieces = np.clip(pz.pieces, 0, 255).astype(np.uint8)
    truth = Truth.with_pieces(pz.rows, pz.cols, pz.origin, pz.turns, pieces)
    by_identity = Truth(pz.rows, pz.cols, pz.origin, pz.turns)
    layout = _true_layout(truth, 0)
    k0, k1 = (int(np.flatnonzero(pz.origin == o)[0]) for o in (0, 1))
    swapped = layout.copy()
    swapped[[k0, k1], 1:3] = swapped[[k1, k0], 1:3]
    swapped[k0, 3], swapped[k1, 3] = 1, 3  # and turned: a flat piece looks the same
    assert truth.misplaced(swapped) == []  # a person cannot tell
    assert sorted(by_identity.misplaced(swapped)) == sorted([k0, k1])
    moved = layout.copy()
    k5 = int(np.flatnonzero(pz.origin == 5)[0])
    moved[k5, 1] += 10
    assert truth.misplaced(moved) == [k5]
    assert not truth.pair_correct(moved, k5, int(np.flatnonzero(pz.origin == 4)[0]))


def test_a_merge_is_judged_by_whether_its_two_parts_continue_each_other() -> None:
    pz = make_puzzle(_image(), 4, seed=1)
    truth = Truth.with_pieces(pz.rows, pz.cols, pz.origin, pz.turns,
                              np.clip(pz.pieces, 0, 255).astype(np.uint8))
    ks = [int(np.flatnonzero(pz.origin == o)[0]) for o in range(len(pz.origin))]
    for q in range(4):
        layout = _true_layout(truth, q)
        part = np.zeros(len(layout), dtype=np.int8)
        part[[ks[o] for o in (10, 11, 16, 17)]] = 1  # a 2x2 block: rows 1-2, columns 4-5
        assert truth.merge_correct(layout, part)
        step = np.array(turn_coords(0, 1, q))  # one column right in the original
        shifted = layout.copy()
        shifted[part == 1, 1:3] += step  # the block one column too far: a wrong merge
        assert not truth.merge_correct(shifted, part)
        # The piece of A at the seam moved along with the block: the responsible pair
        # (9, 10) sits as in the original, yet the block is wrong against the rest of A.
        shifted[ks[9], 1:3] += step
        assert truth.pair_correct(shifted, ks[9], ks[10])
        assert not truth.merge_correct(shifted, part)
