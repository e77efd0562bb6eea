"""Sessions that survive SIGKILLs: what a restart from the log costs, and that it changes
nothing else.

Per scenario: one uninterrupted multi-process run, then one run per kill seed in which
every process named below is killed with SIGKILL (`coordinator.session.chaos`: at drawn
points of its progress); each restarted process rebuilds from the recording. Reported:
whether the session ended ok with every agent's output digest equal to the
uninterrupted run's, the kills, the rebuild times the new processes printed, the events
a restarted recorder got from the launcher, and the wall time against the
uninterrupted run (median over the kill seeds).

    python benchmarks/restart.py --seeds 0,1,2 --json benchmarks/results/restart.json
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console

from coordinator.session.chaos import Chaos
from coordinator.session.launcher import Launcher
from coordinator.session.plan import Scenario
from coordinator.session.puzzle_scenarios import PuzzleSpec, puzzle_scenario
from coordinator.session.scenarios import get_scenario
from recorder.node import RECORDER_ID
from recorder.reader import read_envelopes
from recorder.replay import output_digests, verify

PUZZLES = (PuzzleSpec("puzzle1", "skimage:chelsea", 28, 224, 168),
           PuzzleSpec("puzzle2", "skimage:coffee", 28, 224, 168))
SCENARIOS: dict[str, tuple[Callable[[], Scenario], dict[str, int]]] = {
    # paced at 5x so that kills land mid-session (it takes about 8 s uninterrupted)
    "puzzle-small": (lambda: puzzle_scenario(
        "jisa", PUZZLES, agent={"sc_policy": "entropy", "sc_threshold": 3.0},
        supervisor={"sa_interval_s": 1.0}).with_overrides(rate=5.0),
        {"coordinator": 2, "puzzle1": 2, "puzzle2": 2, "supervisor": 2, RECORDER_ID: 2}),
    "slam-60s": (lambda: get_scenario("slam").with_overrides(sim_seconds=60.0),
                 {"robot": 2, "world": 2, "coordinator": 2, "arhmd": 2, "supervisor": 2,
                  RECORDER_ID: 2}),
}
REBUILT = re.compile(r"rebuilt from (\d+) recorded inputs in ([0-9.]+) s")


def _launch(sc: Scenario, out: Path, baseline: list[Any] | None, victims: dict[str, int],
            seed: int) -> tuple[dict[str, Any], Chaos | None]:
    launcher = Launcher(sc, 3, out, out.name, console=Console(quiet=True))
    chaos = Chaos.drawn(launcher, baseline, victims, seed).start() \
        if baseline is not None else None
    result = launcher.run()
    return result.summary, chaos


def _errors(logs: Path) -> list[str]:
    """What restarted processes said when they gave up (their one-line errors)."""
    return [line for f in sorted(logs.glob("*.restart-*.log"))
            for line in f.read_text(errors="replace").splitlines()
            if line.startswith("error:")]


def _rebuilds(logs: Path) -> list[dict[str, Any]]:
    out = []
    for f in sorted(logs.glob("*.restart-*.log")):
        m = REBUILT.search(f.read_text(errors="replace"))
        if m:
            out.append({"process": f.name.split(".")[0], "inputs": int(m.group(1)),
                        "rebuild_s": float(m.group(2))})
    return out


def run(name: str, seeds: list[int], work: Path) -> dict[str, Any]:
    make, victims = SCENARIOS[name]
    sc = make()
    base_summary, _ = _launch(sc, work / f"{name}-baseline", None, victims, 0)
    base_events = read_envelopes(work / f"{name}-baseline" / "session.mcap")
    base = output_digests(base_events)
    runs = []
    for seed in seeds:
        out = work / f"{name}-chaos-{seed}"
        summary, chaos = _launch(sc, out, base_events, victims, seed)
        assert chaos is not None
        events = read_envelopes(out / "session.mcap")
        backfilled = [r.get("backfilled", 0) for r in summary["restarts"].get(RECORDER_ID, [])]
        runs.append({
            "seed": seed, "ok": summary["ok"], "reason": summary["reason"].splitlines()[0],
            "digests_equal": output_digests(events) == base,
            "replay_verify": verify(out / "session.mcap").ok,
            "kills": dict(chaos.killed), "restarts": {
                k: len(v) for k, v in summary["restarts"].items()},
            "rebuilds": _rebuilds(out / "logs"), "recorder_backfilled": backfilled,
            "restart_errors": _errors(out / "logs"),
            "gaps": summary["recorder"].get("gaps"),
            "wall_s": summary["wall_seconds"],
        })
    walls = [r["wall_s"] for r in runs]
    rebuild = [b["rebuild_s"] for r in runs for b in r["rebuilds"]]
    return {"scenario": name, "baseline_wall_s": base_summary["wall_seconds"],
            "baseline_ok": base_summary["ok"], "runs": runs,
            "all_ok_and_equal": all(r["ok"] and r["digests_equal"] and r["replay_verify"]
                                    for r in runs),
            "median_wall_s": statistics.median(walls),
            "median_wall_ratio": round(statistics.median(walls)
                                       / base_summary["wall_seconds"], 3),
            "rebuild_s_median": statistics.median(rebuild) if rebuild else None,
            "rebuild_s_max": max(rebuild) if rebuild else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--seeds", default="0,1,2", help="kill seeds (where the kills land)")
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    results = []
    with tempfile.TemporaryDirectory(prefix="jisa-restart-") as tmp:
        for name in args.scenarios.split(","):
            print(f"{name}: an uninterrupted run, then {len(seeds)} with SIGKILLs ...",
                  file=sys.stderr, flush=True)
            r = run(name, seeds, Path(tmp))
            results.append(r)
            kills = statistics.median(sum(x["kills"].values()) for x in r["runs"])
            print(f"{name:13s} ok+equal {r['all_ok_and_equal']!s:5s}  kills/run {kills:4.0f}  "
                  f"wall {r['baseline_wall_s']:6.1f} s -> {r['median_wall_s']:6.1f} s "
                  f"(x{r['median_wall_ratio']:.2f})  rebuild median "
                  f"{r['rebuild_s_median']} s, max {r['rebuild_s_max']} s", flush=True)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0 if all(r["all_ok_and_equal"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
