"""Fuzz every reducer of the catalogue with well-typed but hostile events, at scale:
the properties of tests/backbone/test_fuzz_reducers.py (a step never raises, its
outputs round-trip through the codec, a rejection leaves the state as it was) on
`--examples` examples per agent kind, each of 1 to 4 events fed to a fresh copy of
the kind's realistic state (tests/backbone/fuzz.py builds them).

Problems are recorded, not raised: the table counts the inputs, the rejections and the
distinct problems per kind (a problem is one kind, one symptom, one input kind and one
place), and the JSON holds one example of each.

    python benchmarks/fuzz_reducers.py --json benchmarks/results/fuzz-reducers.json
    python benchmarks/fuzz_reducers.py --kinds robot,puzzle --examples 500 --seed 3
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the tests package

from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from tests.backbone import fuzz


def run_kind(kind: str, examples: int, rng_seed: int, every: int) -> dict[str, Any]:
    tally = fuzz.Tally()
    done = [0]
    t0 = time.perf_counter()
    fuzz.base_case(kind)  # built before the clock starts
    t0 = time.perf_counter()

    @seed(rng_seed)
    @settings(max_examples=examples, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(data=st.data())
    def run(data: st.DataObject) -> None:
        fuzz.check(kind, data.draw(fuzz.inputs_for(kind)), tally)
        done[0] += 1
        if done[0] % every == 0:
            print(f"  {kind}: {done[0]}/{examples} examples, {tally.inputs} inputs, "
                  f"{len(tally.problems)} problems, {time.perf_counter() - t0:.0f} s",
                  file=sys.stderr, flush=True)

    run()
    seconds = time.perf_counter() - t0
    distinct: dict[tuple[str, str, str, str], fuzz.Problem] = {}
    counts: dict[tuple[str, str, str, str], int] = {}
    for p in tally.problems:
        sig = p.signature()
        distinct.setdefault(sig, p)
        counts[sig] = counts.get(sig, 0) + 1
    refused = sum(1 for p in tally.problems if p.what == "input the codec refuses")
    return {
        "kind": kind, "examples": done[0], "inputs": tally.inputs,
        "rejections": tally.rejections, "seconds": round(seconds, 2),
        "crashes": sum(1 for p in tally.problems if p.what == "crash"),
        "unencodable_outputs": sum(1 for p in tally.problems
                                   if p.what == "unencodable output"),
        "changed_on_rejection": sum(1 for p in tally.problems
                                    if p.what == "state changed on rejection"),
        "inputs_refused_by_codec": refused,
        "distinct_problems": [
            {"what": p.what, "input_kind": p.event.kind, "source": p.event.source,
             "times": counts[sig], "input": repr(p.event.body)[:800],
             "detail": p.detail[-1500:]}
            for sig, p in distinct.items()],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--examples", type=int, default=3500,
                    help="examples per agent kind (each 1-4 events; default 3500, about "
                    "10^5 inputs over the 13 kinds)")
    ap.add_argument("--kinds", default=",".join(sorted(fuzz.REDUCERS)),
                    help="comma-separated agent kinds (default: every kind)")
    ap.add_argument("--seed", type=int, default=0, help="the search's seed (default 0)")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)
    kinds = [k for k in args.kinds.split(",") if k]
    unknown = sorted(set(kinds) - set(fuzz.REDUCERS))
    if unknown or args.examples < 1:
        ap.error(f"unknown kinds {unknown}" if unknown else "--examples must be >= 1")
    warnings.simplefilter("ignore")  # numpy's overflow warnings on hostile values
    rows = []
    t0 = time.perf_counter()
    for kind in kinds:
        print(f"{kind} ...", file=sys.stderr, flush=True)
        rows.append(run_kind(kind, args.examples, args.seed, max(args.examples // 4, 1)))
    total = time.perf_counter() - t0
    head = f"{'kind':18s} {'inputs':>8s} {'rejections':>10s} {'crashes':>8s} " \
        f"{'unencodable':>11s} {'changed':>8s} {'distinct':>8s} {'seconds':>8s}"
    print(head)
    for r in rows:
        print(f"{r['kind']:18s} {r['inputs']:8d} {r['rejections']:10d} {r['crashes']:8d} "
              f"{r['unencodable_outputs']:11d} {r['changed_on_rejection']:8d} "
              f"{len(r['distinct_problems']):8d} {r['seconds']:8.1f}")
    inputs = sum(r["inputs"] for r in rows)
    problems = sum(len(r["distinct_problems"]) for r in rows)
    print(f"{'total':18s} {inputs:8d} {sum(r['rejections'] for r in rows):10d} "
          f"{sum(r['crashes'] for r in rows):8d} "
          f"{sum(r['unencodable_outputs'] for r in rows):11d} "
          f"{sum(r['changed_on_rejection'] for r in rows):8d} {problems:8d} {total:8.1f}")
    for r in rows:
        for p in r["distinct_problems"]:
            print(f"\n{r['kind']}: {p['what']} on {p['input_kind']} ({p['times']}x)\n"
                  f"  input: {p['input'][:300]}\n  {p['detail'].strip().splitlines()[-1]}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"examples_per_kind": args.examples,
                                         "seed": args.seed, "inputs": inputs,
                                         "seconds": round(total, 1), "kinds": rows},
                                        indent=1) + "\n")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
