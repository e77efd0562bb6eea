"""When the puzzle agent asks the supervisor about a merge (its asking rule).

Pure functions of the reconstruction, the compatibilities, the GLCM entropies and the
rule's parameters (:class:`AskingRule`, built from the agent's config); nothing here
knows the agent's state.

Two policies (config `sc_policy`): `entropy`, the paper's and the default: ask when
either piece's GLCM entropy is below `sc_threshold` and the match is not sure (normalised
MGC at least `sure_score`); `expected_cost` (agents/puzzle/confidence.py): ask iff
`p_err * damage > ask_cost`, `p_err` the predicted probability that the merge is wrong,
damage the pieces of the smaller cluster, `ask_cost` the price of a request in misplaced
pieces.

Learning from answers (`learn_from_answers`; agents/interaction/profile.py): with the
profile of the supervisor's answers to merge requests, the entropy rule's threshold is
scaled by `min(1, change_rate / PRIOR_RATE)` (a person who approves nearly everything
is asked about less and less), and the expected-cost rule's `p_err` by the profile's
calibration (the declines that came over the declines it predicted).

`frame_defer: K` (any policy; 0: off): once the TBR has dropped the frame, a merge that
moves at most K pieces and grows the other cluster's bounding box past the frame is set
aside, neither asked nor committed (:func:`outgrows_frame`). See
docs/results/puzzle-confidence.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from agents.interaction.profile import AnswerProfile, threshold_scale
from bus_schema.tasks import MERGE_APPROVAL

from . import confidence
from .compatibility import Compatibility
from .entropy import edge_entropy
from .tbr import MergeProposal, TreeReconstruction

ScPolicy = Literal["entropy", "expected_cost"]
#: Default SC threshold (bits of GLCM entropy, 16 levels); see docs/puzzle-jisa.md for
#: the calibration that chose it.
DEFAULT_THRESHOLD = 2.25
#: Normalised MGC below which a merge counts as sure whatever its entropy; see the
#: calibration in docs/puzzle-jisa.md.
DEFAULT_SURE_SCORE = 0.1


@dataclass(frozen=True)
class AskingRule:
    """The asking rule's parameters."""

    #: "entropy" (the paper's) or "expected_cost" (confidence.py)
    policy: ScPolicy = "entropy"
    #: entropy: ask below this GLCM entropy (bits)
    threshold: float = DEFAULT_THRESHOLD
    #: entropy: a merge whose normalised MGC is below this (the best match this many
    #: times better than the second best) is sure enough to need no request
    sure_score: float = DEFAULT_SURE_SCORE
    #: expected_cost: the price of a request, in misplaced pieces
    ask_cost: float = confidence.DEFAULT_ASK_COST
    #: once the TBR has dropped the frame, a cluster of at most this many pieces whose
    #: merge would grow the other beyond the frame is set aside, not asked (0: off)
    frame_defer: int = 0

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> AskingRule:
        policy = config.get("sc_policy", "entropy")
        if policy not in ("entropy", "expected_cost"):
            raise ValueError(f"sc_policy must be entropy or expected_cost, not {policy!r}")
        ask_cost = float(config.get("ask_cost", confidence.DEFAULT_ASK_COST))
        if not ask_cost >= 0.0:
            raise ValueError(f"ask_cost must be a number of pieces >= 0, not {ask_cost!r}")
        return cls(policy=policy,
                   threshold=float(config.get("sc_threshold", DEFAULT_THRESHOLD)),
                   sure_score=float(config.get("sure_score", DEFAULT_SURE_SCORE)),
                   ask_cost=ask_cost, frame_defer=int(config.get("frame_defer", 0)))


def self_confidence(rule: AskingRule, tbr: TreeReconstruction, compat: Compatibility,
                    entropies: np.ndarray[Any, Any], p: MergeProposal,
                    learned: AnswerProfile | None = None
                    ) -> tuple[str, float, float] | None:
    """(sc_metric, sc_value, sc_threshold) when the proposal needs the supervisor under
    the rule, else None (commit it alone). `learned`: the supervisor's answer profile
    when the agent learns from answers."""
    e = p.edge
    if rule.policy == "entropy":
        sc = min(edge_entropy(entropies, e.piece_a, e.side_a),
                 edge_entropy(entropies, e.piece_b, e.side_b))
        threshold = rule.threshold * threshold_scale(learned, MERGE_APPROVAL)
        if sc < threshold and e.score >= rule.sure_score:
            return "glcm_entropy", sc, round(threshold, 6)
        return None
    p_err = confidence.MODEL.p_error(confidence.features(tbr, compat, entropies, p))
    if learned is not None:
        p_err = min(1.0, p_err * learned.calibration(MERGE_APPROVAL))
    dmg = confidence.damage(tbr, p)
    if confidence.should_ask(p_err, dmg, rule.ask_cost):
        return "p_error", p_err, round(confidence.break_even(rule.ask_cost, dmg), 6)
    return None


def outgrows_frame(tbr: TreeReconstruction, p: MergeProposal, rows: int, cols: int,
                   max_pieces: int) -> bool:
    """The frame (`rows` x `cols`, either way round) is dropped and the proposal moves a
    cluster of at most `max_pieces` pieces so that the other's bounding box grows past
    the frame."""
    if tbr.frame is None or tbr.frame_active or tbr.cluster_size(p.moved) > max_pieces:
        return False
    kept = p.cluster_b if p.moved == p.cluster_a else p.cluster_a
    before = tbr.layout(kept)[:, 1:3].max(axis=0)
    after = tbr.proposal_layout(p)[:, 1:3].max(axis=0)
    if bool(np.all(after == before)):
        return False  # into the other's bounding box: a hole, not an overhang
    h, w = int(after[0]) + 1, int(after[1]) + 1
    return not ((h <= rows and w <= cols) or (h <= cols and w <= rows))
