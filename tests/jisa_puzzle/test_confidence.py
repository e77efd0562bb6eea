"""The self-confidence model (probability of a wrong merge) and the expected-cost asking
rule of the puzzle agent."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest

from agents.puzzle import confidence
from agents.puzzle.compatibility import Compatibility
from agents.puzzle.entropy import edge_entropy, piece_entropies
from agents.puzzle.jisa_agent import PuzzleAgent
from agents.puzzle.pieces import make_puzzle
from agents.puzzle.tbr import STEP, MergeProposal, TreeReconstruction
from bus_schema.events import HelpRequest, HelpResponse
from bus_schema.puzzle import PuzzleSolved

from .helpers import AgentFeed


def _tiny() -> tuple[TreeReconstruction, Compatibility, np.ndarray[Any, Any]]:
    """A 3x4 puzzle of 8 px pieces cut from a smooth, textured synthetic image."""
    yy, xx = np.mgrid[0:24, 0:32].astype(np.float64)
    image = np.stack([120 + 100 * np.sin(xx / 5.0) * np.cos(yy / 7.0),
                      80 + 3 * xx + 2 * yy, 200 - 4 * yy + np.cos(xx / 3.0) * 20], axis=-1)
    pz = make_puzzle(np.clip(image, 0, 255).astype(np.uint8), 8, 3)
    pieces = pz.pieces.astype(np.float32)
    compat = Compatibility.from_pieces(pieces)
    tbr = TreeReconstruction(compat, frame=(pz.rows, pz.cols))
    return tbr, compat, piece_entropies(pieces)


def _pairs_from_layout(tbr: TreeReconstruction, p: MergeProposal) -> set[tuple[int, int]]:
    """Independently: the (kept side, moved side) pairs that touch in the merged layout."""
    layout = tbr.proposal_layout(p)
    moved = {int(q) for q in tbr.layout(p.moved)[:, 0]}
    cell = {(int(y), int(x)): (int(q), int(t)) for q, y, x, t in layout}
    out = set()
    for q, y, x, t in layout:
        if int(q) not in moved:
            continue
        for d, (sy, sx) in enumerate(STEP):
            other = cell.get((int(y) + sy, int(x) + sx))
            if other is not None and other[0] not in moved:
                out.add((4 * other[0] + (d + 2 - other[1]) % 4, 4 * int(q) + (d - int(t)) % 4))
    return out


def test_features_on_a_tiny_puzzle() -> None:
    tbr, compat, ent = _tiny()
    seen_seam = False
    while (p := tbr.propose()) is not None:
        es, fs = confidence.seam_pairs(tbr, p)
        pairs = set(zip(es, fs, strict=True))
        assert pairs == _pairs_from_layout(tbr, p)
        e = p.edge
        own = {4 * e.piece_a + e.side_a, 4 * e.piece_b + e.side_b}
        assert any({a, b} == own for a, b in pairs)  # the edge itself is on the seam
        x = confidence.features(tbr, compat, ent, p)
        assert x.shape == (len(confidence.FEATURES),)
        f = dict(zip(confidence.FEATURES, x.tolist(), strict=True))
        others = len(pairs) - 1
        assert f["seam_pairs"] == pytest.approx(np.log1p(others))
        assert f["log_score"] == pytest.approx(np.log(max(e.score, confidence.SCORE_FLOOR)))
        assert f["best_buddy"] == float(e.best_buddy)
        sizes = sorted((tbr.cluster_size(p.cluster_a), tbr.cluster_size(p.cluster_b)))
        assert (f["log_small"], f["log_large"]) == pytest.approx(tuple(np.log(sizes)))
        assert confidence.damage(tbr, p) == sizes[0]
        assert f["entropy"] == pytest.approx(min(edge_entropy(ent, e.piece_a, e.side_a),
                                                 edge_entropy(ent, e.piece_b, e.side_b)))
        if others:
            seen_seam = True
            assert 0.0 <= f["seam_agree"] <= 1.0 and f["seam_log_max"] >= f["seam_log_mean"]
        else:
            assert f["seam_log_mean"] == f["seam_log_max"] == f["seam_agree"] == 0.0
        tbr.commit(p)
    assert seen_seam, "the tiny puzzle should have a merge that closes a seam"


def test_p_error_is_monotone_in_the_score() -> None:
    assert confidence.MODEL.weights[0] > 0
    base = np.array(confidence.MODEL.mean)
    ps = []
    for log_score in np.linspace(-7, 3, 21):
        x = base.copy()
        x[0] = log_score
        ps.append(confidence.MODEL.p_error(x))
    assert all(0.0 < p < 1.0 for p in ps)
    assert all(b > a for a, b in itertools.pairwise(ps))


def test_the_asking_rule_is_expected_cost() -> None:
    assert confidence.should_ask(0.5, 3, 1.0)       # 1.5 > 1
    assert not confidence.should_ask(0.2, 3, 1.0)   # 0.6 < 1
    assert not confidence.should_ask(0.25, 4, 1.0)  # equal: not worth it
    assert confidence.break_even(1.0, 4) == 0.25
    for p in (0.01, 0.1, 0.3, 0.9):
        for dmg in (1, 2, 10, 200):
            for cost in (0.05, 0.5, 5.0):
                assert confidence.should_ask(p, dmg, cost) == (p > confidence.break_even(cost, dmg))


def test_fit_logistic_recovers_a_known_model() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4000, 2))
    y = rng.random(4000) < 1 / (1 + np.exp(-(0.5 + 2.0 * x[:, 0] - 1.0 * x[:, 1])))
    m = confidence.fit_logistic(x, y, ridge=0.0)
    raw = np.array(m.weights) / np.array(m.scale)
    assert raw == pytest.approx([2.0, -1.0], abs=0.2)


def _requests(mode: str = "sc", decide: str = "approve", **config: Any
              ) -> list[tuple[str, float, float, tuple[int, ...]]]:
    """Drive a chelsea puzzle to the end, answering every merge request with `decide`;
    the requests (metric, value, threshold, pieces) in order."""
    f = AgentFeed(mode, **config)
    out = f.task()
    seen = []
    for _ in range(3000):
        if any(isinstance(o, PuzzleSolved) for o in out):
            return seen
        [r] = [o for o in out if isinstance(o, HelpRequest)]
        seen.append((r.sc_metric, r.sc_value, r.sc_threshold, tuple(r.payload["pieces"])))
        out = f.send(HelpResponse(r.request_id, decide, "supervisor"))
    raise AssertionError("never solved")


def test_entropy_is_the_default_and_asks_as_before() -> None:
    # (a threshold above the default: this small chelsea puzzle is well textured)
    default = dict(sc_threshold=4.0, sure_score=0.1)
    without = _requests(**default)
    assert without == _requests(sc_policy="entropy", **default)
    assert without and all(m == "glcm_entropy" and t == 4.0 for m, _, t, _ in without)
    # The paper's rule, computed here on its own: the same requests in the same order.
    f = AgentFeed("sc", **default)
    f.task()
    st = f.state
    tbr = TreeReconstruction(st.compat, frame=(st.task.rows, st.task.cols),  # type: ignore
                             merge_support=st.options.merge_support)
    ent = st.entropies
    expected = []
    while (p := tbr.propose()) is not None:
        e = p.edge
        sc = min(edge_entropy(ent, e.piece_a, e.side_a), edge_entropy(ent, e.piece_b, e.side_b))  # type: ignore
        if sc < 4.0 and e.score >= 0.1:
            expected.append(("glcm_entropy", round(sc, 6), 4.0, (e.piece_a, e.piece_b)))
        tbr.commit(p)
    assert without == expected


def test_expected_cost_asks_with_p_error_and_break_even() -> None:
    # (small prices: this small chelsea puzzle is easy, few merges are doubtful)
    cheap = _requests(sc_policy="expected_cost", ask_cost=0.01)
    assert cheap and all(m == "p_error" and v * 0.01 / t > 0.01 - 1e-6 for m, v, t, _ in cheap)
    assert all(v > t for _, v, t, _ in cheap)  # p_err above the break-even probability
    dear = _requests(sc_policy="expected_cost", ask_cost=0.03)
    assert 0 < len(dear) < len(cheap)
    assert _requests(sc_policy="expected_cost", ask_cost=1e9) == []
    # The same seed, the same requests (the reducer is deterministic).
    assert cheap == _requests(sc_policy="expected_cost", ask_cost=0.01)


def test_autonomous_mode_never_asks_under_either_policy() -> None:
    assert _requests("autonomous", sc_policy="expected_cost", ask_cost=0.0) == []


def test_bad_policy_config_is_refused() -> None:
    with pytest.raises(ValueError, match="sc_policy"):
        PuzzleAgent().init("puzzle1", {"sc_policy": "sometimes"}, 0)
    with pytest.raises(ValueError, match="ask_cost"):
        PuzzleAgent().init("puzzle1", {"sc_policy": "expected_cost", "ask_cost": -1}, 0)
