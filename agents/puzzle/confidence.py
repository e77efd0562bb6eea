"""Self-confidence of a proposed merge as a probability of error, and the asking rule
priced as expected cost.

Theory of operation. The paper's SC metric, GLCM entropy, says how much texture a piece
has, not how sure its match is: it asks on more than half of the merges to catch the
wrong ones. Here the agent predicts the chance ``p_err`` that a proposed merge is wrong
(as the supervisor would judge it: the two parts of the temporary cluster do not
continue each other) from what it knows at that moment:

* ``log_score``: log of the proposal edge's normalised MGC (score / second best);
* ``best_buddy``: each side is the other's unique best match;
* the *seam*: every other pair of pieces the merge makes adjacent, not just the edge.
  ``seam_pairs`` (log 1 + their number), ``seam_log_mean`` and ``seam_log_max`` (mean and
  worst log normalised MGC of those pairs), ``seam_agree`` (the share of them that fit
  better than the second-best partner, normalised MGC < 1);
* ``log_small`` and ``log_large``: log of the sizes of the two clusters;
* ``entropy``: the paper's GLCM entropy (min of the two responsible pieces).

A logistic model ``p_err = 1 / (1 + exp(-(b0 + w . z)))`` on the standardised features
``z = (x - mean) / scale``, fitted by Newton's method with a small ridge on labelled
merges of the calibration photographs (``benchmarks/puzzle_sc_calibration.py --fit``).

Asking rule (``sc_policy = "expected_cost"``): a wrong merge the supervisor does not
see misplaces, in expectation, the pieces of the smaller cluster (``damage``); a
request costs the supervisor's attention, priced as ``ask_cost`` misplaced pieces. The
agent asks iff ``p_err * damage > ask_cost``, i.e. iff ``p_err`` exceeds the break-even
probability ``ask_cost / damage``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.puzzle.compatibility import Compatibility
from agents.puzzle.entropy import edge_entropy
from agents.puzzle.tbr import STEP, MergeProposal, TreeReconstruction

FloatArray = NDArray[np.float64]

FEATURES: tuple[str, ...] = ("log_score", "best_buddy", "seam_pairs", "seam_log_mean",
                             "seam_log_max", "seam_agree", "log_small", "log_large", "entropy")

#: Floor of the normalised scores before the log (a sure match scores about 0).
SCORE_FLOOR = 1e-3

#: Default price of a request in misplaced pieces (see docs/results/puzzle-confidence.md).
DEFAULT_ASK_COST = 1.0


@dataclass(frozen=True)
class ErrorModel:
    """Logistic model of the probability that a merge is wrong."""

    mean: tuple[float, ...]
    scale: tuple[float, ...]
    weights: tuple[float, ...]
    bias: float

    def logit(self, x: Sequence[float] | FloatArray) -> float:
        z = (np.asarray(x, np.float64) - np.asarray(self.mean)) / np.asarray(self.scale)
        return float(self.bias + float(np.dot(np.asarray(self.weights), z)))

    def p_error(self, x: Sequence[float] | FloatArray) -> float:
        t = self.logit(x)
        # Numerically safe logistic function.
        if t >= 0:
            return 1.0 / (1.0 + float(np.exp(-t)))
        e = float(np.exp(t))
        return e / (1.0 + e)


#: Fitted by `python benchmarks/puzzle_sc_calibration.py --fit --seeds 3` on the
#: calibration photographs (CALIBRATION_IMAGES, seeds 0-2; 22,424 proposals, 12,843
#: wrong): the merges proposed in the autonomous run and in a run that rejects every
#: wrong proposal, each run weighing the same; labels from the ground truth as the
#: simulated supervisor judges a merge (parts that continue each other).
MODEL = ErrorModel(
    mean=(-1.8176, 0.7325, 0.3276, -0.4233, -0.3683, 0.2682, 0.3669, 1.817, 2.2081),
    scale=(1.3342, 0.4426, 0.544, 0.8109, 0.7935, 0.4392, 0.721, 1.8253, 1.2041),
    weights=(1.5165, -1.2081, -0.6259, 0.2501, 0.1275, -0.5415, 0.2134, 0.1841, -0.3498),
    bias=-3.3632,
)

#: The scikit-image photographs the model is fitted on; the others are for evaluation
#: only (benchmarks/puzzle_effort.py never runs these).
#: Each half has a photograph with a few wrong merges (astronaut / retina), one that the
#: TBR solves alone (coffee / chelsea, stereo_motorcycle) and a hard or odd one
#: (hubble_deep_field, immunohistochemistry / rocket, whose wrong merges are big).
CALIBRATION_IMAGES: tuple[str, ...] = ("astronaut", "coffee", "hubble_deep_field",
                                       "immunohistochemistry")
EVALUATION_IMAGES: tuple[str, ...] = ("chelsea", "retina", "rocket", "stereo_motorcycle")


def seam_pairs(tbr: TreeReconstruction, p: MergeProposal) -> tuple[list[int], list[int]]:
    """Edge sides ``(e, f)`` of every pair of pieces the proposed merge makes adjacent,
    the proposal's own edge included: ``e`` a side of the kept cluster's piece, ``f`` the
    side of the moved cluster's piece that touches it."""
    es: list[int] = []
    fs: list[int] = []
    for other, q, dy, dx, dt in tbr.seam(p):
        d = STEP.index((dy, dx))  # in `other`'s own frame its side d faces direction d
        es.append(4 * other + d)
        fs.append(4 * q + (d + 2 - dt) % 4)
    return es, fs


def features(tbr: TreeReconstruction, compat: Compatibility, entropies: FloatArray,
             p: MergeProposal) -> FloatArray:
    """The feature vector (FEATURES order) of a proposed merge in the current state."""
    e = p.edge
    own = {4 * e.piece_a + e.side_a, 4 * e.piece_b + e.side_b}
    es, fs = seam_pairs(tbr, p)
    keep = [k for k in range(len(es)) if es[k] not in own and fs[k] not in own]
    if keep:
        scores = compat.normalised(np.array([es[k] for k in keep], np.int64),
                                   np.array([fs[k] for k in keep], np.int64))
        logs = np.log(np.maximum(scores.astype(np.float64), SCORE_FLOOR))
        mean, worst, agree = float(logs.mean()), float(logs.max()), float(np.mean(scores < 1.0))
    else:
        mean = worst = agree = 0.0
    sa, sb = tbr.cluster_size(p.cluster_a), tbr.cluster_size(p.cluster_b)
    ent = min(edge_entropy(entropies, e.piece_a, e.side_a),
              edge_entropy(entropies, e.piece_b, e.side_b))
    return np.array([np.log(max(e.score, SCORE_FLOOR)), float(e.best_buddy),
                     np.log1p(len(keep)), mean, worst, agree,
                     np.log(min(sa, sb)), np.log(max(sa, sb)), ent], dtype=np.float64)


def damage(tbr: TreeReconstruction, p: MergeProposal) -> int:
    """Pieces a wrong merge misplaces in expectation: the smaller cluster's."""
    return min(tbr.cluster_size(p.cluster_a), tbr.cluster_size(p.cluster_b))


def break_even(ask_cost: float, dmg: float) -> float:
    """The probability of error above which asking pays: ``ask_cost / damage``."""
    return ask_cost / max(dmg, 1e-12)


def should_ask(p_err: float, dmg: float, ask_cost: float) -> bool:
    """The expected-cost rule: ask iff ``p_err * damage > ask_cost``."""
    return p_err * dmg > ask_cost


def fit_logistic(x: FloatArray, y: NDArray[np.bool_], ridge: float = 1e-2,
                 iterations: int = 50, weight: FloatArray | None = None) -> ErrorModel:
    """Weighted logistic regression of ``y`` (True: wrong merge) on ``x`` (rows of
    FEATURES) by Newton's method (iteratively reweighted least squares) on standardised
    features, with an L2 penalty ``ridge`` (per unit of weight) on the weights, not the
    bias. ``weight``: per row (default 1)."""
    x = np.asarray(x, np.float64)
    t = np.asarray(y, np.float64)
    sw = np.ones(len(x)) if weight is None else np.asarray(weight, np.float64)
    mean = np.average(x, axis=0, weights=sw)
    scale = np.sqrt(np.average((x - mean) ** 2, axis=0, weights=sw))
    scale[scale < 1e-9] = 1.0
    z = np.column_stack([np.ones(len(x)), (x - mean) / scale])
    w = np.zeros(z.shape[1])
    penalty = np.full(z.shape[1], ridge * float(sw.sum()))
    penalty[0] = 0.0
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-np.clip(z @ w, -30, 30)))
        grad = z.T @ (sw * (p - t)) + penalty * w
        hess = (z * (sw * p * (1 - p))[:, None]).T @ z + np.diag(penalty + 1e-9)
        step = np.linalg.solve(hess, grad)
        w -= step
        if float(np.max(np.abs(step))) < 1e-10:
            break
    return ErrorModel(tuple(float(v) for v in mean), tuple(float(v) for v in scale),
                      tuple(float(v) for v in w[1:]), float(w[0]))
