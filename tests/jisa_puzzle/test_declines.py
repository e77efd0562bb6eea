"""Declines that tell the solver something: merges past the frame set aside
(`frame_defer`), pieces deferred after declines (`defer_after`, `defer_to`), the damage
of a wrong single piece (`single_damage`), and the TBR's set_aside / requeue."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents.puzzle.compatibility import Compatibility
from agents.puzzle.jisa_agent import PuzzleAgent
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
    st = PuzzleAgent().init("puzzle1", {"frame_defer": 2}, 0)
    st.tbr, st.task = tbr, task
    tbr.frame_active = False  # as after relax_frame: clusters may outgrow the image
    seen = set()
    while (p := tbr.propose()) is not None:
        kept = p.cluster_b if p.moved == p.cluster_a else p.cluster_a
        before = tbr.layout(kept)[:, 1:3].max(axis=0) + 1
        h, w = (tbr.proposal_layout(p)[:, 1:3].max(axis=0) + 1).tolist()
        fits = (h <= task.rows and w <= task.cols) or (h <= task.cols and w <= task.rows)
        grows = (h, w) != tuple(before.tolist())
        expected = tbr.cluster_size(p.moved) <= 2 and grows and not fits
        assert PuzzleAgent._outgrows_frame(st, p) == expected
        seen.add(expected)
        tbr.frame_active = True
        assert not PuzzleAgent._outgrows_frame(st, p)  # within the frame: never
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


def _parts(r: HelpRequest) -> tuple[int, int]:
    part = r.arrays["part"]
    n_b = int(part.sum())
    return min(n_b, len(part) - n_b), max(n_b, len(part) - n_b)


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


def test_a_deferred_piece_is_not_asked_about_alone_again() -> None:
    cfg = dict(sc_policy="expected_cost", ask_cost=0.01)
    _, free = _drive(**cfg)  # type: ignore[arg-type]
    f, deferring = _drive(**cfg, defer_after=1)  # type: ignore[arg-type]
    assert f.state.counts["deferred_skips"] > 0 and len(deferring) < len(free)
    declined: set[int] = set()
    for r, _ in deferring:
        small, large = _parts(r)
        if small != 1:
            continue
        part = r.arrays["part"]
        lone_part = 1 if int(part.sum()) == 1 else 0
        lone = int(r.arrays["layout"][list(part).index(lone_part), 0])
        assert lone not in declined, f"piece {lone} was deferred and asked about again"
        if large > 1:
            declined.add(lone)
    assert declined
    # Deferral to the end: the same pieces wait, then come back.
    g, _ = _drive(**cfg, defer_after=1, defer_to="end")  # type: ignore[arg-type]
    assert g.state.endgame and g.state.counts["deferred_skips"] > 0


def test_without_declines_deferral_changes_nothing() -> None:
    cfg = dict(sc_policy="expected_cost", ask_cost=0.01)
    plain = [(r.sc_value, r.payload["pieces"]) for r, _ in _drive(decide="approve", **cfg)[1]]
    assert plain == [(r.sc_value, r.payload["pieces"]) for r, _ in
                     _drive(decide="approve", defer_after=1, **cfg)[1]]  # type: ignore[arg-type]


def test_single_damage_prices_a_wrong_single_piece() -> None:
    cfg = dict(sc_policy="expected_cost", ask_cost=0.01, single_damage=2)
    _, reqs = _drive(decide="approve", **cfg)  # type: ignore[arg-type]
    singles = [r for r, _ in reqs if _parts(r)[0] == 1]
    assert singles and all(r.sc_threshold == pytest.approx(0.005) for r in singles)
    assert all(r.sc_threshold == pytest.approx(0.01 / _parts(r)[0])
               for r, _ in reqs if _parts(r)[0] > 1)


def test_bad_defer_config_is_refused() -> None:
    with pytest.raises(ValueError, match="defer_to"):
        PuzzleAgent().init("puzzle1", {"defer_to": "later"}, 0)
