"""Declines that tell the solver something: merges past the frame set aside
(`frame_defer`) and the TBR's set_aside / requeue; the variants measured and not kept
are refused."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents.puzzle import asking
from agents.puzzle.compatibility import Compatibility
from agents.puzzle.jisa_agent import REMOVED_KEYS, PuzzleAgent
from agents.puzzle.pieces import make_puzzle
from agents.puzzle.tbr import EdgeStatus, TreeReconstruction
from bus_schema.events import HelpRequest, HelpResponse
from bus_schema.puzzle import PuzzleSolved, PuzzleTask

from .helpers import AgentFeed


def _tiny(rows: int = 3, cols: int = 4) -> tuple[TreeReconstruction, PuzzleTask]:
    """A small puzzle of 8 px pieces cut from a smooth synthetic image."""
    yy, xx = np.mgrid[0:8 * rows, 0:8 * cols].astype(np.float64)
    image = np.stack([120 + 100 * np.sin(xx / 5.0) * np.cos(yy / 7.0),
                      80 + 3 * xx + 2 * yy, 200 - 4 * yy + np.cos(xx / 3.0) * 20], axis=-1)
    pz = make_puzzle(np.clip(image, 0, 255).astype(np.uint8), 8, 3)
    pieces = np.clip(np.rint(pz.pieces), 0, 255).astype(np.uint8)
    tbr = TreeReconstruction(Compatibility.from_pieces(pieces.astype(np.float32)),
                             frame=(pz.rows, pz.cols))
    return tbr, PuzzleTask("puzzle1", "tiny", pz.rows, pz.cols, pieces)


def test_set_aside_edges_come_back_only_when_requeued() -> None:
    tbr, _ = _tiny()
    first = tbr.propose()
    assert first is not None
    eid = tbr.set_aside(first)
    assert tbr.status(eid) == EdgeStatus.UNUSED and tbr.pending is None
    second = tbr.propose()
    assert second is not None and second.edge.id != eid
    tbr.reject(second)
    tbr.requeue([second.edge.id])  # deleted, not set aside: stays deleted
    assert tbr.status(second.edge.id) == EdgeStatus.DELETED
    tbr.requeue([eid])
    again = tbr.propose()
    assert again is not None and again.edge.id == eid  # the best edge, back in the queue


def test_outgrowing_the_frame_is_detected_only_once_the_frame_is_dropped() -> None:
    tbr, real = _tiny()
    # The agent is told a 2x2 frame: the right 3x4 assembly outgrows it.
    task = PuzzleTask("puzzle1", "tiny", 2, 2, real.pieces)
    tbr.frame_active = False  # as after relax_frame: clusters may outgrow the image
    seen = set()
    while (p := tbr.propose()) is not None:
        kept = p.cluster_b if p.moved == p.cluster_a else p.cluster_a
        before = tbr.layout(kept)[:, 1:3].max(axis=0) + 1
        h, w = (tbr.proposal_layout(p)[:, 1:3].max(axis=0) + 1).tolist()
        fits = (h <= task.rows and w <= task.cols) or (h <= task.cols and w <= task.rows)
        grows = (h, w) != tuple(before.tolist())
        expected = tbr.cluster_size(p.moved) <= 2 and grows and not fits
        assert asking.outgrows_frame(tbr, p, task.rows, task.cols, 2) == expected
        seen.add(expected)
        tbr.frame_active = True
        assert not asking.outgrows_frame(tbr, p, task.rows, task.cols, 2)  # never inside
        tbr.frame_active = False
        tbr.commit(p)
    assert seen == {True, False}, "the tiny puzzle should grow past its frame sometimes"


def _drive(mode: str = "sc", decide: str = "decline", **config: Any
           ) -> tuple[AgentFeed, list[tuple[HelpRequest, bool]]]:
    """A chelsea puzzle to the end, every merge request answered `decide`; the requests
    and whether the TBR had dropped the frame when each was made."""
    f = AgentFeed(mode, **config)
    out = f.task()
    seen = []
    for _ in range(3000):
        if any(isinstance(o, PuzzleSolved) for o in out):
            return f, seen
        [r] = [o for o in out if isinstance(o, HelpRequest)]
        assert f.state.tbr is not None
        seen.append((r, f.state.tbr.frame_active))
        out = f.send(HelpResponse(r.request_id, decide, "supervisor"))
    raise AssertionError("never solved")


def test_frame_defer_asks_no_overhang_of_a_small_cluster() -> None:
    # Declining everything makes the TBR drop the frame; the merges past it are set aside.
    f, deferring = _drive(sc_policy="expected_cost", ask_cost=0.01, frame_defer=1000)
    assert f.state.task is not None and f.state.tbr is not None
    rows, cols = f.state.task.rows, f.state.task.cols

    def overhang(r: HelpRequest) -> bool:
        h, w = (r.arrays["layout"][:, 1:3].max(axis=0) + 1).tolist()
        return not ((h <= rows and w <= cols) or (h <= cols and w <= rows))

    assert not f.state.tbr.frame_active and f.state.counts["outside_frame"] > 0
    assert deferring and not any(overhang(r) for r, _ in deferring)
    # Without declines the frame holds and nothing is set aside.
    g, _ = _drive(decide="approve", sc_policy="expected_cost", ask_cost=0.01,
                  frame_defer=1000)
    assert g.state.counts["outside_frame"] == 0


def test_a_removed_variant_is_refused_not_ignored() -> None:
    assert set(REMOVED_KEYS) == {"decline_budget", "defer_after", "defer_to", "single_damage"}
    for key, value in (("decline_budget", 1), ("defer_after", 0), ("defer_to", "fill"),
                       ("single_damage", None)):
        with pytest.raises(ValueError) as err:
            PuzzleAgent().init("puzzle1", {"sc_policy": "expected_cost", key: value}, 0)
        assert str(err.value) == (f"{key} was measured and not kept "
                                  "(docs/results/puzzle-confidence.md); commit 299a20c has it")
    # The kept keys still go through.
    st = PuzzleAgent().init("puzzle1", {"sc_policy": "expected_cost", "ask_cost": 0.7,
                                        "frame_defer": 20, "learn_after": 2}, 0)
    assert st.rule == asking.AskingRule("expected_cost", ask_cost=0.7, frame_defer=20)
