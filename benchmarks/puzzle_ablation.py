"""Measure the effect of each solver improvement on the scikit-image photographs.

Usage: python benchmarks/puzzle_ablation.py [--seeds K] [--images a,b] [--json out.json]
       [CONFIG ...] where CONFIG is name=field:value,field:value over SolverOptions
       (no CONFIG: the paper's baseline, each improvement alone, and all of them).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time

from agents.puzzle.images import BENCHMARK_SIZE, SKIMAGE_PHOTOGRAPHS, fit_to, skimage_photograph
from agents.puzzle.metrics import accuracy, to_placement
from agents.puzzle.pieces import make_puzzle
from agents.puzzle.solver import SolverOptions, solve


def parse_config(text: str) -> tuple[str, SolverOptions]:
    name, _, body = text.partition("=")
    kwargs: dict[str, object] = {}
    fields = {f.name: f for f in dataclasses.fields(SolverOptions)}
    for item in filter(None, body.split(",")):
        key, _, value = item.partition(":")
        default = getattr(SolverOptions(), key)
        kwargs[key] = (
            value.lower() in ("1", "true", "yes")
            if isinstance(default, bool)
            else type(default)(value)
        )
        assert key in fields
    return name, SolverOptions(**kwargs)  # type: ignore[arg-type]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--images", default=",".join(SKIMAGE_PHOTOGRAPHS))
    ap.add_argument("--piece-size", type=int, default=28)
    ap.add_argument("--json")
    ap.add_argument("configs", nargs="*")
    args = ap.parse_args()
    configs = [parse_config(c) for c in args.configs] or [("default", SolverOptions())]
    names = args.images.split(",")
    images = {n: fit_to(skimage_photograph(n), *BENCHMARK_SIZE) for n in names}
    out: dict[str, object] = {}
    for cname, options in configs:
        rows = []
        for n in names:
            for seed in range(args.seeds):
                pz = make_puzzle(images[n], args.piece_size, seed)
                t = time.perf_counter()
                sol = solve(pz.pieces, pz.rows, pz.cols, options)
                dt = time.perf_counter() - t
                acc = accuracy(*to_placement(sol.grid, sol.turns, pz.origin, pz.turns))
                rows.append((n, seed, acc.direct, acc.neighbor, acc.perfect, dt))
        print(f"== {cname}: {options}")
        for n in names:
            rs = [r for r in rows if r[0] == n]
            print(
                f"  {n:22s} direct {statistics.fmean(r[2] for r in rs):6.1%}"
                f"  neighbor {statistics.fmean(r[3] for r in rs):6.1%}"
                f"  perfect {sum(r[4] for r in rs)}/{len(rs)}"
                f"  {statistics.median(r[5] for r in rs):.2f} s"
            )
        d = statistics.fmean(r[2] for r in rows)
        nb = statistics.fmean(r[3] for r in rows)
        print(
            f"  {'MEAN':22s} direct {d:6.1%}  neighbor {nb:6.1%}"
            f"  perfect {sum(r[4] for r in rows)}/{len(rows)}"
            f"  median {statistics.median(r[5] for r in rows):.2f} s",
            flush=True,
        )
        out[cname] = {
            "options": dataclasses.asdict(options),
            "direct": d,
            "neighbor": nb,
            "runs": [
                dict(
                    zip(
                        ("image", "seed", "direct", "neighbor", "perfect", "seconds"),
                        r,
                        strict=True,
                    )
                )
                for r in rows
            ],
        }
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
