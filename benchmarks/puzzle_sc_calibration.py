"""Calibrate the puzzle agent's SC threshold: run the autonomous TBR on photographs,
record each committed merge's SC value (min GLCM entropy of the two responsible pieces)
and whether the merge was right (ground truth), then report, per threshold, the share of
merges that would ask the supervisor and the share of wrong merges they would catch.
Then, among the merges that would ask at the default threshold, per cut-off of the
normalised MGC: the share a "sure match" cut-off would spare and the wrong merges among
those (they would go through unasked).

    python benchmarks/puzzle_sc_calibration.py --seeds 2 --json out.json

With ``--fit``, instead: fit the self-confidence model of agents/puzzle/confidence.py
(probability that a merge is wrong) on the calibration photographs only
(``confidence.CALIBRATION_IMAGES``), from the merges the TBR proposes in two runs per
puzzle (one commits every proposal, as autonomy does; one rejects every wrong proposal,
as a perfect supervisor would, so the states after declines are seen too), each
labelled by the ground truth as the simulated supervisor judges a merge; print the
constants to put into ``confidence.MODEL``:

    python benchmarks/puzzle_sc_calibration.py --fit --seeds 3
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from agents.puzzle.compatibility import Compatibility
from agents.puzzle.entropy import edge_entropy, piece_entropies
from agents.puzzle.images import BENCHMARK_SIZE, SKIMAGE_PHOTOGRAPHS, fit_to, skimage_photograph
from agents.puzzle.pieces import make_puzzle
from agents.puzzle.tbr import TreeReconstruction
from agents.supervisor.puzzle_judge import Truth


def merges(name: str, seed: int) -> list[tuple[float, bool, float]]:
    image = fit_to(skimage_photograph(name), *BENCHMARK_SIZE)
    pz = make_puzzle(image, 28, seed)
    truth = Truth(pz.rows, pz.cols, pz.origin, pz.turns)
    compat = Compatibility.from_pieces(pz.pieces)
    tbr = TreeReconstruction(compat, frame=(pz.rows, pz.cols), relax_frame=True)
    ent = piece_entropies(pz.pieces)
    out = []
    while (p := tbr.propose()) is not None:
        e = p.edge
        sc = min(edge_entropy(ent, e.piece_a, e.side_a), edge_entropy(ent, e.piece_b, e.side_b))
        ok = truth.pair_correct(tbr.proposal_layout(p), e.piece_a, e.piece_b)
        out.append((sc, ok, e.score))
        tbr.commit(p)
    return out


def labelled_features(name: str, seed: int, oracle: bool
                      ) -> tuple[list[np.ndarray], list[bool], list[int]]:
    """Features, wrong-or-not and damage of every merge the TBR proposes on one puzzle
    (pieces rounded to 8 bits, as a puzzle task carries them). ``oracle``: wrong
    proposals are rejected instead of committed."""
    from agents.puzzle.confidence import damage, features

    image = fit_to(skimage_photograph(name), *BENCHMARK_SIZE)
    pz = make_puzzle(image, 28, seed)
    pieces8 = np.clip(np.rint(pz.pieces), 0, 255).astype(np.uint8)
    pieces = pieces8.astype(np.float32)
    truth = Truth.with_pieces(pz.rows, pz.cols, pz.origin, pz.turns, pieces8)
    compat = Compatibility.from_pieces(pieces)
    tbr = TreeReconstruction(compat, frame=(pz.rows, pz.cols), relax_frame=True)
    ent = piece_entropies(pieces)
    xs, wrong, dmg = [], [], []
    while (p := tbr.propose()) is not None:
        layout = tbr.proposal_layout(p)
        in_b = {int(q) for q in tbr.layout(p.cluster_b)[:, 0]}
        part = np.array([int(r[0]) in in_b for r in layout], dtype=np.int8)
        ok = truth.merge_correct(layout, part)
        xs.append(features(tbr, compat, ent, p))
        wrong.append(not ok)
        dmg.append(damage(tbr, p))
        if oracle and not ok:
            tbr.reject(p)
        else:
            tbr.commit(p)
    return xs, wrong, dmg


def fit(seeds: int, json_path: str | None) -> None:
    from agents.puzzle.confidence import CALIBRATION_IMAGES, FEATURES, fit_logistic

    xs: list[np.ndarray] = []
    ys: list[bool] = []
    ws: list[float] = []
    for name in CALIBRATION_IMAGES:
        for seed in range(seeds):
            for oracle in (False, True):
                x, y, _ = labelled_features(name, seed, oracle)
                xs += x
                ys += y
                # Every run weighs the same in all: the hard photograph's thousands of
                # proposals do not drown the others.
                ws += [1.0 / len(y)] * len(y)
                print(f"{name} seed {seed} {'oracle' if oracle else 'autonomous'}: "
                      f"{len(y)} proposals, {sum(y)} wrong", file=sys.stderr)
    x_arr, y_arr = np.array(xs), np.array(ys)
    model = fit_logistic(x_arr, y_arr, weight=np.array(ws) * len(ws))
    p = np.array([model.p_error(r) for r in x_arr])
    print(f"{len(y_arr)} proposals ({', '.join(CALIBRATION_IMAGES)}, seeds 0-{seeds - 1}), "
          f"{int(y_arr.sum())} wrong; mean p_err of the wrong "
          f"{p[y_arr].mean():.3f}, of the right {p[~y_arr].mean():.3f}")
    for name, w in zip(FEATURES, model.weights, strict=True):
        print(f"  {name:14s} {w:+.3f}")
    r = lambda v: tuple(round(float(a), 4) for a in v)  # noqa: E731
    print(f"MODEL = ErrorModel(\n    mean={r(model.mean)},\n    scale={r(model.scale)},\n"
          f"    weights={r(model.weights)},\n    bias={round(model.bias, 4)},\n)")
    if json_path:
        with open(json_path, "w") as f:
            json.dump({"proposals": len(y_arr), "wrong": int(y_arr.sum()),
                       "features": FEATURES, "mean": model.mean, "scale": model.scale,
                       "weights": model.weights, "bias": model.bias}, f, indent=2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--json", default=None)
    ap.add_argument("--fit", action="store_true",
                    help="fit the self-confidence model on the calibration photographs")
    args = ap.parse_args()
    if args.fit:
        fit(args.seeds, args.json)
        return
    rows = []
    for name in SKIMAGE_PHOTOGRAPHS:
        for seed in range(args.seeds):
            rows += [(name, seed, sc, ok, score) for sc, ok, score in merges(name, seed)]
    sc = np.array([r[2] for r in rows])
    ok = np.array([r[3] for r in rows])
    print(f"{len(rows)} merges, {int((~ok).sum())} wrong; SC quantiles (bits):",
          np.round(np.quantile(sc, [0.05, 0.25, 0.5, 0.75, 0.95]), 2).tolist())
    table = []
    for th in np.arange(1.0, 6.01, 0.25):
        flagged = sc < th
        caught = float((flagged & ~ok).sum() / max((~ok).sum(), 1))
        table.append({"threshold": round(float(th), 2), "flagged": float(flagged.mean()),
                      "wrong_caught": caught,
                      "precision": float((flagged & ~ok).sum() / max(flagged.sum(), 1))})
        print(f"threshold {th:4.2f}: asks on {flagged.mean():6.1%} of merges, catches "
              f"{caught:6.1%} of the wrong ones")
    from agents.puzzle.jisa_agent import DEFAULT_THRESHOLD

    score = np.array([r[4] for r in rows])
    asks = sc < DEFAULT_THRESHOLD
    sure_table = []
    for cut in (0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5):
        spared = asks & (score < cut)
        wrong = int((spared & ~ok).sum())
        sure_table.append({"sure_score": cut, "spared": float(spared.sum() / max(asks.sum(), 1)),
                           "wrong_unasked": wrong,
                           "wrong_images": sorted({r[0] for r, s_, o in zip(rows, spared, ok,
                                                                            strict=True)
                                                   if s_ and not o})})
        print(f"sure below {cut:4.2f}: spares {sure_table[-1]['spared']:6.1%} of the requests, "
              f"{wrong} of them wrong {sure_table[-1]['wrong_images']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"merges": len(rows), "wrong": int((~ok).sum()), "table": table,
                       "sure_table": sure_table}, f, indent=2)


if __name__ == "__main__":
    main()
