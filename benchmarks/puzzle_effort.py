"""Supervisor effort against accuracy of the puzzle agent's two asking rules.

For each asking rule and each value of its knob, solve the evaluation photographs
(agents/puzzle/confidence.py: EVALUATION_IMAGES, never those the self-confidence model
was fitted on) in the modes autonomous, sc and jisa, each puzzle in-process with the
coordinator and the simulated supervisor (coordinator.session.harness.run_jisa_puzzle),
and report per point: mean direct accuracy, mean look-alike direct accuracy
(direct_appearance), perfect puzzles, requests / approved / declined / timed out per
puzzle, and the supervisor's busy time per puzzle. Rules and knobs:

* entropy (the paper's): the GLCM entropy threshold in bits (`sc_threshold`);
* expected_cost: the price of a request in misplaced pieces (`ask_cost`): ask iff
  p_err * damage > ask_cost;
* expected_cost+frame: the same with `frame_defer` (--frame-defer, default 20): once
  the TBR has dropped the frame, a merge that would grow a cluster past the frame is
  set aside instead of asked (agents/puzzle/asking.py).

Writes a JSON file of every run and of the points, and a PNG of look-alike direct
accuracy against requests per puzzle (both rules on one plot; sc and jisa panels).

    python benchmarks/puzzle_effort.py                    # quick: seed 0, a short sweep
    python benchmarks/puzzle_effort.py --full             # seeds 0-2, the whole sweep
    python benchmarks/puzzle_effort.py --frame-costs 0.7  # only this point of the new series
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

QUICK_THRESHOLDS = (1.5, 2.25, 3.0)
FULL_THRESHOLDS = (1.0, 1.5, 2.0, 2.25, 2.5, 3.0)
QUICK_COSTS = (0.1, 0.3, 1.0)
FULL_COSTS = (0.03, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 2.0)
FRAME_POLICY = "expected_cost+frame"
#: frame_defer of the expected_cost+frame series (overridden by --frame-defer)
FRAME_DEFER = [20]
KEYS = ("requests", "approved", "declined", "placed", "timed_out", "supervisor_busy_s")


def _image(name: str) -> np.ndarray[Any, Any]:
    from agents.puzzle.images import BENCHMARK_SIZE, fit_to, skimage_photograph

    return fit_to(skimage_photograph(name), *BENCHMARK_SIZE)


def run_one(job: tuple[str, int, str, str, float]) -> dict[str, Any]:
    """One puzzle: (image, seed, mode, policy, knob) -> the harness record."""
    from coordinator.session.harness import run_jisa_puzzle

    name, seed, mode, series, knob = job
    place = series.endswith(PLACE)
    series_core = series.removesuffix(PLACE)
    learn = series_core.endswith(LEARN)
    policy = series_core.removesuffix(LEARN)
    agent: dict[str, Any] = {"sc_policy": "expected_cost" if policy == FRAME_POLICY
                             else policy}
    agent["sc_threshold" if policy == "entropy" else "ask_cost"] = knob
    # Stated for every series: new sessions' defaults (puzzle_scenarios.ASKING) would
    # otherwise set frame_defer under the other rules too.
    agent["frame_defer"] = FRAME_DEFER[0] if policy == FRAME_POLICY else 0
    if learn:
        agent["learn_from_answers"] = True
    # Stated for every series too: new sessions' supervisor places pieces
    # (puzzle_scenarios.SUPERVISING); the series without +place only approve or decline.
    rec = run_jisa_puzzle(_image(name), 28, seed, mode, name, agent=agent,
                          supervisor={"place": place})
    keep = ("direct", "direct_appearance", "perfect", "merges", "seconds", *KEYS)
    return {"image": name, "seed": seed, "mode": mode, "policy": series, "knob": knob,
            **{k: rec[k] for k in keep}}


def _set_defer(frame_defer: int) -> None:
    FRAME_DEFER[0] = frame_defer


LEARN = "+learn"
#: Suffix of a series whose simulated supervisor answers a wrong merge of a single piece
#: with where the piece goes (agents/supervisor/sim.py: `place`).
PLACE = "+place"


def jobs(images: Sequence[str], seeds: int, modes: Sequence[str],
         thresholds: Sequence[float], costs: Sequence[float],
         frame_costs: Sequence[float] = (), learn: bool = False, place: bool = False
         ) -> list[tuple[str, int, str, str, float]]:
    out: list[tuple[str, int, str, str, float]] = []
    for name in images:
        for seed in range(seeds):
            if "autonomous" in modes:
                out.append((name, seed, "autonomous", "entropy", 0.0))
            for mode in (m for m in modes if m != "autonomous"):
                out += [(name, seed, mode, "entropy", t) for t in thresholds]
                out += [(name, seed, mode, "expected_cost", c) for c in costs]
                out += [(name, seed, mode, FRAME_POLICY, c) for c in frame_costs]
                if learn:  # the same series, learning from the answers
                    out += [(name, seed, mode, "entropy" + LEARN, t) for t in thresholds]
                    out += [(name, seed, mode, FRAME_POLICY + LEARN, c) for c in frame_costs]
                if place:  # the same series, the supervisor placing single pieces
                    out += [(name, seed, mode, "entropy" + PLACE, t) for t in thresholds]
                    out += [(name, seed, mode, FRAME_POLICY + PLACE, c) for c in frame_costs]
    return out


def points(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    groups: dict[tuple[str, str, float], list[dict[str, Any]]] = {}
    for r in runs:
        groups.setdefault((r["mode"], r["policy"], r["knob"]), []).append(r)
    auto = {(r["image"], r["seed"]): r["direct_appearance"] for r in runs
            if r["mode"] == "autonomous"}
    out = []
    for (mode, policy, knob), rs in groups.items():
        # Images on which this point ends below autonomy by more than half a point
        # (look-alike direct, mean over the seeds).
        worse = []
        for name in sorted({r["image"] for r in rs}):
            mine = [r for r in rs if r["image"] == name]
            a = [auto[(name, r["seed"])] for r in mine if (name, r["seed"]) in auto]
            if a and np.mean([r["direct_appearance"] for r in mine]) < np.mean(a) - 0.005:
                worse.append(name)
        out.append({"mode": mode, "policy": policy if mode != "autonomous" else "-",
                    "knob": knob, "puzzles": len(rs),
                    "direct": float(np.mean([r["direct"] for r in rs])),
                    "direct_appearance": float(np.mean([r["direct_appearance"] for r in rs])),
                    "perfect": int(sum(bool(r["perfect"]) for r in rs)),
                    **{k: float(np.mean([r[k] for r in rs])) for k in KEYS},
                    "below_autonomous": worse})
    order = {"autonomous": 0, "sc": 1, "jisa": 2}
    return sorted(out, key=lambda p: (order[p["mode"]], p["policy"], p["knob"]))


def print_table(pts: list[dict[str, Any]]) -> None:
    head = (f"{'mode':10s} {'policy':24s} {'knob':>6s} {'direct':>7s} {'look-alike':>10s} "
            f"{'perfect':>7s} {'requests':>8s} {'approved':>8s} {'declined':>8s} "
            f"{'placed':>6s} {'timed out':>9s} {'busy s':>7s}  below autonomous")
    print(head)
    print("-" * len(head))
    for p in pts:
        knob = "" if p["mode"] == "autonomous" else f"{p['knob']:g}"
        print(f"{p['mode']:10s} {p['policy']:24s} {knob:>6s} {100 * p['direct']:7.2f} "
              f"{100 * p['direct_appearance']:10.2f} {p['perfect']:>3d}/{p['puzzles']:<3d} "
              f"{p['requests']:8.1f} {p['approved']:8.1f} {p['declined']:8.1f} "
              f"{p['placed']:6.1f} {p['timed_out']:9.1f} {p['supervisor_busy_s']:7.1f}  "
              f"{', '.join(p['below_autonomous']) or '-'}")


def plot(pts: list[dict[str, Any]], path: Path) -> None:
    """Look-alike direct accuracy against requests per puzzle, one panel per mode."""
    panels = [m for m in ("sc", "jisa") if any(p["mode"] == m for p in pts)]
    auto = [p for p in pts if p["mode"] == "autonomous"]
    colours = {"entropy": "tab:orange", "expected_cost": "tab:blue",
               FRAME_POLICY: "tab:green", "entropy" + LEARN: "tab:red",
               FRAME_POLICY + LEARN: "tab:purple", "entropy" + PLACE: "tab:brown",
               FRAME_POLICY + PLACE: "black"}
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        _plot_cv2(pts, panels, auto, path)
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4.5), squeeze=False)
    for ax, mode in zip(axes[0], panels, strict=True):
        for policy, colour in colours.items():
            ps = sorted((p for p in pts if p["mode"] == mode and p["policy"] == policy),
                        key=lambda p: p["requests"])
            ax.plot([p["requests"] for p in ps], [100 * p["direct_appearance"] for p in ps],
                    "o-", color=colour, label=policy)
            for p in ps:
                ax.annotate(f"{p['knob']:g}", (p["requests"], 100 * p["direct_appearance"]),
                            fontsize=7, xytext=(3, 3), textcoords="offset points")
        if auto:
            ax.axhline(100 * auto[0]["direct_appearance"], color="grey", ls="--",
                       label="autonomous")
        ax.set_xscale("symlog", linthresh=10)
        ax.set_title(f"{mode} mode")
        ax.set_xlabel("requests per puzzle")
        ax.set_ylabel("look-alike direct accuracy (%)")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _plot_cv2(pts: list[dict[str, Any]], panels: list[str], auto: list[dict[str, Any]],
              path: Path) -> None:
    import cv2

    w, h, m = 640, 480, 70
    colours = {"entropy": (14, 127, 255), "expected_cost": (180, 119, 31),
               FRAME_POLICY: (44, 160, 44), "entropy" + LEARN: (40, 39, 214),
               FRAME_POLICY + LEARN: (189, 103, 148), "entropy" + PLACE: (75, 86, 140),
               FRAME_POLICY + PLACE: (0, 0, 0)}  # BGR
    ys = [100 * p["direct_appearance"] for p in pts]
    y_lo, y_hi = np.floor(min(ys) - 0.5), min(100.0, np.ceil(max(ys) + 0.2)) + 0.2
    x_hi = max(10.0, max(p["requests"] for p in pts) * 1.1)

    def fx(r: float) -> int:  # log(1 + requests) scale
        return int(m + (w - 2 * m) * np.log1p(r) / np.log1p(x_hi))

    def fy(a: float) -> int:
        return int(h - m - (h - 2 * m) * (a - y_lo) / (y_hi - y_lo))

    tiles = []
    font = cv2.FONT_HERSHEY_SIMPLEX
    for mode in panels:
        img = np.full((h, w, 3), 255, np.uint8)
        cv2.rectangle(img, (m, m), (w - m, h - m), (0, 0, 0), 1)
        for r in (0, 3, 10, 30, 100, 300):
            if r <= x_hi:
                cv2.line(img, (fx(r), h - m), (fx(r), h - m + 5), (0, 0, 0), 1)
                cv2.putText(img, str(r), (fx(r) - 8, h - m + 20), font, 0.4, (0, 0, 0), 1)
        for a in np.arange(y_lo, y_hi, 0.5 if y_hi - y_lo <= 4 else 1.0):
            cv2.line(img, (m - 5, fy(a)), (m, fy(a)), (0, 0, 0), 1)
            cv2.putText(img, f"{a:.1f}", (m - 48, fy(a) + 4), font, 0.4, (0, 0, 0), 1)
        if auto:
            ya = fy(100 * auto[0]["direct_appearance"])
            for x0 in range(m, w - m, 12):
                cv2.line(img, (x0, ya), (min(x0 + 6, w - m), ya), (128, 128, 128), 1)
        shown = [(policy, colour) for policy, colour in colours.items()
                 if any(p["mode"] == mode and p["policy"] == policy for p in pts)]
        for k, (policy, colour) in enumerate(shown):
            ps = sorted((p for p in pts if p["mode"] == mode and p["policy"] == policy),
                        key=lambda p: p["requests"])
            xy = [(fx(p["requests"]), fy(100 * p["direct_appearance"])) for p in ps]
            for a, b in itertools.pairwise(xy):
                cv2.line(img, a, b, colour, 2, cv2.LINE_AA)
            for p, c in zip(ps, xy, strict=True):
                cv2.circle(img, c, 4, colour, -1, cv2.LINE_AA)
                cv2.putText(img, f"{p['knob']:g}", (c[0] + 4, c[1] - 5), font, 0.35, colour, 1)
            cv2.putText(img, policy, (m + 10, m + 18 + 16 * k), font, 0.45, colour, 1)
        cv2.putText(img, "autonomous (dashed)", (m + 10, m + 18 + 16 * len(shown)), font, 0.45,
                    (128, 128, 128), 1)
        cv2.putText(img, f"{mode} mode: look-alike direct (%) vs requests per puzzle",
                    (m - 40, m - 25), font, 0.5, (0, 0, 0), 1)
        tiles.append(img)
    cv2.imwrite(str(path), np.hstack(tiles))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=None,
                    help="use the first N evaluation photographs (default: all 4)")
    ap.add_argument("--calibration", action="store_true",
                    help="run on the calibration photographs instead (to choose a knob "
                         "there before reporting it on the evaluation ones)")
    ap.add_argument("--seeds", type=int, default=None,
                    help="seeds 0..K-1 per photograph (default 1; 3 with --full)")
    ap.add_argument("--full", action="store_true",
                    help="the whole sweep of both knobs and 3 seeds")
    ap.add_argument("--thresholds", default=None,
                    help="entropy thresholds in bits, comma-separated "
                    f"(default {','.join(map(str, QUICK_THRESHOLDS))}; full: "
                    f"{','.join(map(str, FULL_THRESHOLDS))})")
    ap.add_argument("--costs", default=None,
                    help="ask_cost values in pieces, comma-separated "
                    f"(default {','.join(map(str, QUICK_COSTS))}; full: "
                    f"{','.join(map(str, FULL_COSTS))}; 'none': no such series)")
    ap.add_argument("--frame-costs", default=None,
                    help="ask_cost values of the expected_cost+frame series "
                    "(default: as --costs; 'none': no such series)")
    ap.add_argument("--frame-defer", type=int, default=FRAME_DEFER[0],
                    help=f"frame_defer of that series (default {FRAME_DEFER[0]})")
    ap.add_argument("--mode", action="append", default=None,
                    help="autonomous, sc, jisa; repeatable (default all three)")
    ap.add_argument("--learn", action="store_true",
                    help="also run the entropy and expected_cost+frame series learning from "
                         "the answers (learn_from_answers), as series NAME+learn")
    ap.add_argument("--place", action="store_true",
                    help="also run the entropy and expected_cost+frame series with a "
                         "supervisor who answers a wrong merge of a single piece with where "
                         "it goes (as new sessions' does), as series NAME+place")
    ap.add_argument("--processes", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/puzzle-effort.json"))
    ap.add_argument("--png", type=Path, default=Path("benchmarks/results/puzzle-effort.png"))
    args = ap.parse_args()
    from agents.puzzle.confidence import CALIBRATION_IMAGES, EVALUATION_IMAGES

    if args.calibration:
        images = list(CALIBRATION_IMAGES[: args.images])
    else:
        images = list(EVALUATION_IMAGES[: args.images])
        assert not set(images) & set(CALIBRATION_IMAGES)
    seeds = args.seeds or (3 if args.full else 1)
    parse = lambda s: tuple(float(v) for v in s.split(",") if v)  # noqa: E731
    thresholds = parse(args.thresholds) if args.thresholds else (
        FULL_THRESHOLDS if args.full else QUICK_THRESHOLDS)
    costs = () if args.costs == "none" else (
        parse(args.costs) if args.costs else (FULL_COSTS if args.full else QUICK_COSTS))
    frame_costs = () if args.frame_costs == "none" else (
        parse(args.frame_costs) if args.frame_costs else costs)
    FRAME_DEFER[0] = args.frame_defer
    modes = args.mode or ["autonomous", "sc", "jisa"]
    todo = jobs(images, seeds, modes, thresholds, costs, frame_costs, args.learn, args.place)
    print(f"{len(todo)} puzzles on {', '.join(images)}, seeds 0-{seeds - 1}", file=sys.stderr)
    start = time.perf_counter()
    runs: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=max(1, args.processes), initializer=_set_defer,
                             initargs=(args.frame_defer,)) as pool:
        for k, rec in enumerate(pool.map(run_one, todo), 1):
            runs.append(rec)
            print(f"[{k}/{len(todo)} {time.perf_counter() - start:6.1f} s] {rec['image']} "
                  f"seed {rec['seed']} {rec['mode']} {rec['policy']} {rec['knob']:g}: "
                  f"look-alike {100 * rec['direct_appearance']:.2f}, "
                  f"{rec['requests']} requests", file=sys.stderr)
    pts = points(runs)
    print_table(pts)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({
        "argv": sys.argv[1:], "images": images, "seeds": seeds,
        "frame_defer": args.frame_defer,
        "calibration_images": list(CALIBRATION_IMAGES), "points": pts, "runs": runs},
        indent=1))
    plot(pts, args.png)
    print(f"wrote {args.json} and {args.png} ({time.perf_counter() - start:.0f} s)",
          file=sys.stderr)


if __name__ == "__main__":
    main()
