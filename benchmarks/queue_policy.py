"""The coordinator's queue policies side by side on the full session (one simulated
supervisor serving the robot, the headset and two puzzles), run in-process (the same
reducers, shells and lockstep rounds as `jisa launch`, without Zenoh).

For each policy (`arrival`: blocking first, then arrival, the order of earlier rounds;
`cost`: the cost of waiting over the expected answer time, `coordinator.interaction_cost`)
and seed: the median and longest wait of the robot's pose requests, the puzzles'
accuracy and requests, SLAM success and global map F1, the supervisor's busy time.

    python benchmarks/queue_policy.py --seeds 0,1,2 --json benchmarks/results/queue-policy.json
    python benchmarks/queue_policy.py --robot-r-th 0.9 --seeds 0,1,2   # a robot that asks
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from coordinator.session.inprocess import run_in_process
from coordinator.session.plan import Scenario
from coordinator.session.scenarios import full_scenario
from coordinator.session.summary import application_summaries, end_reason

POLICIES = ("arrival", "cost")


def _with_policy(sc: Scenario, policy: str, r_th: float | None) -> Scenario:
    def plan(a: Any) -> Any:
        if a.agent_id == "coordinator":
            return dataclasses.replace(a, config={**a.config, "queue_policy": policy})
        if a.agent_id == "robot" and r_th is not None:
            return dataclasses.replace(a, config={**a.config, "r_th": r_th})
        return a

    return dataclasses.replace(sc, agents=tuple(plan(a) for a in sc.agents))


def _run(job: tuple[str, int, float | None]) -> dict[str, Any]:
    policy, seed, r_th = job
    sc = _with_policy(full_scenario(), policy, r_th)
    t0 = time.perf_counter()
    res = run_in_process(sc, seed)
    s = application_summaries(sc, res.events)
    slam, puzzle = s["slam"], s["puzzle"]
    pose = slam["request_waits"].get("robot:pose_estimation",
                                     {"requests": 0, "median_wait_s": None, "max_wait_s": None})
    rows = puzzle["puzzles"].values()
    return {"policy": policy, "seed": seed, "robot_r_th": r_th,
            "reason": end_reason(res.reason, sc),
            "sim_seconds": round(res.sim_ns / 1e9, 1),
            "wall_seconds": round(time.perf_counter() - t0, 2),
            "pose_requests": pose["requests"], "pose_wait_median_s": pose["median_wait_s"],
            "pose_wait_max_s": pose["max_wait_s"],
            "slam_success": slam["success"], "global_map_f1": slam["global_map_f1"],
            "puzzle_direct": [r.get("direct") for r in rows],
            "puzzle_requests": [r["requests"] for r in rows],
            "slam_waits": slam["request_waits"],
            "puzzle_waits": puzzle["request_waits"],
            "supervisor_busy_s": puzzle["supervisor_busy_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2", help="comma-separated session seeds")
    ap.add_argument("--policies", default=",".join(POLICIES))
    ap.add_argument("--jobs", type=int, default=2, help="sessions run in parallel")
    ap.add_argument("--robot-r-th", type=float, default=None,
                    help="the robot asks for its pose below this N_eff / N (default the "
                         "robot's 0.5, at which the arena's filter rarely asks)")
    ap.add_argument("--json", type=Path, default=None, help="write the rows here")
    args = ap.parse_args()
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        sys.exit("error: --seeds takes comma-separated integers")
    policies = args.policies.split(",")
    if bad := [p for p in policies if p not in POLICIES]:
        sys.exit(f"error: unknown policy {bad[0]!r} (known: {', '.join(POLICIES)})")
    jobs = [(p, s, args.robot_r_th) for p in policies for s in seeds]
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for i, row in enumerate(pool.map(_run, jobs), 1):
            print(f"[{i}/{len(jobs)}] {row['policy']} seed {row['seed']}: pose wait median "
                  f"{row['pose_wait_median_s']} s over {row['pose_requests']} requests",
                  file=sys.stderr)
            rows.append(row)
    print(f"{'policy':8s} {'seeds':>5s} {'pose wait median s':>19s} {'pose wait max s':>16s} "
          f"{'puzzle direct':>14s} {'puzzle requests':>16s} {'SLAM ok':>7s} {'busy s':>7s}")
    summary = {}
    for p in policies:
        rs = [r for r in rows if r["policy"] == p]
        med = [r["pose_wait_median_s"] for r in rs if r["pose_wait_median_s"] is not None]
        mx = [r["pose_wait_max_s"] for r in rs if r["pose_wait_max_s"] is not None]
        direct = [d for r in rs for d in r["puzzle_direct"] if d is not None]
        req = [q for r in rs for q in r["puzzle_requests"]]
        summary[p] = {
            "pose_wait_median_s": statistics.median(med) if med else None,
            "pose_wait_max_s": max(mx) if mx else None,
            "puzzle_direct_mean": statistics.fmean(direct) if direct else None,
            "puzzle_requests_mean": statistics.fmean(req) if req else None,
            "slam_success": sum(bool(r["slam_success"]) for r in rs),
            "supervisor_busy_s_mean": statistics.fmean(r["supervisor_busy_s"] for r in rs)}
        m = summary[p]
        print(f"{p:8s} {len(rs):5d} {m['pose_wait_median_s']!s:>19s} "
              f"{m['pose_wait_max_s']!s:>16s} {m['puzzle_direct_mean'] or 0:14.4f} "
              f"{m['puzzle_requests_mean'] or 0:16.1f} {m['slam_success']:7d} "
              f"{m['supervisor_busy_s_mean']:7.1f}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"rows": rows, "summary": summary}, indent=1) + "\n")


if __name__ == "__main__":
    main()
