"""The documented API, used the way the JISA layer will: pause at each proposal,
decline some, delete pieces, approve the trim frame, fill, render, digest."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.compatibility import Compatibility
from agents.puzzle.metrics import accuracy, to_placement
from agents.puzzle.pieces import make_puzzle, oriented
from agents.puzzle.render import render_layout
from agents.puzzle.tbr import EdgeStatus, TreeReconstruction
from agents.puzzle.trimming import apply_frame, fill, piece_confidence, trim_frame


def test_a_supervised_session_on_the_library(photo: NDArray[np.uint8]) -> None:
    puzzle = make_puzzle(photo, 28, seed=9)
    compat = Compatibility.from_pieces(puzzle.pieces)
    tbr = TreeReconstruction(compat, frame=(puzzle.rows, puzzle.cols))
    steps = 0
    while (proposal := tbr.propose()) is not None:
        layout = tbr.proposal_layout(proposal)
        image = render_layout(puzzle.pieces, layout)
        assert image.shape == (28 * (layout[:, 1].max() + 1), 28 * (layout[:, 2].max() + 1), 3)
        a = proposal.edge.piece_a
        pixels = oriented(puzzle.pieces, a, tbr.piece_turns(a))
        assert pixels.shape == (28, 28, 3)
        if steps % 7 == 3:
            tbr.reject(proposal)  # "decline": the edge is deleted
            assert tbr.status(proposal.edge.id) == EdgeStatus.DELETED
        else:
            tbr.commit(proposal)
        steps += 1
        if steps == 30:
            biggest = tbr.cluster_ids()[0]
            victims = tbr.layout(biggest)[:2, 0].tolist()
            tbr.delete_pieces(victims)
            assert all(tbr.cluster_of(v) == v for v in victims)
    assert tbr.is_complete()
    main = tbr.layout(tbr.cluster_ids()[0])
    frame = trim_frame(main, puzzle.rows, puzzle.cols, piece_confidence(compat))
    grid, turns, trimmed = apply_frame(main, frame, puzzle.rows, puzzle.cols)
    grid, turns = fill(compat, grid, turns, trimmed)
    acc = accuracy(*to_placement(grid, turns, puzzle.origin, puzzle.turns))
    assert acc.perfect  # declined edges have alternatives in this textured photograph
    again = TreeReconstruction(compat, frame=(puzzle.rows, puzzle.cols))
    again.run()
    assert len(again.digest()) == 64
