"""Calibrate the puzzle agent's SC threshold: run the autonomous TBR on photographs,
record each committed merge's SC value (min GLCM entropy of the two responsible pieces)
and whether the merge was right (ground truth), then report, per threshold, the share of
merges that would ask the supervisor and the share of wrong merges they would catch.
Then, among the merges that would ask at the default threshold, per cut-off of the
normalised MGC: the share a "sure match" cut-off would spare and the wrong merges among
those (they would go through unasked).

    python benchmarks/puzzle_sc_calibration.py --seeds 2 --json out.json
"""

from __future__ import annotations

import argparse
import json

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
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
