"""JISA sessions on recorded logs (`--scenario slam-log`), run in-process (the same
reducers, shells and lockstep rounds as `jisa launch`, without Zenoh): the ATE of the
robot's trajectory with the supervisor, and of the same robot alone on the same scans
and odometry noise (the summary's `autonomous` re-run), the requests, the
supervisor's busy time and the wall time, per seed.

    python benchmarks/slam_jisa_log.py --seeds 0,1,2,3,4,5,6,7,8 --jobs 2 \
        --json benchmarks/results/slam-jisa-real-log.json
    python benchmarks/slam_jisa_log.py --log freiburg-079-corrected.log.gz --seeds 0
    python benchmarks/slam_jisa_log.py --supervisor judge='"map"'   # a supervisor variant
    python benchmarks/slam_jisa_log.py --set graze_margin=1         # a filter variant
    python benchmarks/slam_jisa_log.py --robot learn_from_answers=true   # a robot variant

A log given by name is looked up in the shared SLAM data directory
(`coordinator.session.slam_experiment.default_data_dir`).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from dataclasses import fields
from functools import partial
from pathlib import Path
from typing import Any

from agents.sim.carmen import OdometryNoise
from bus_schema.tasks import POSE_ESTIMATION
from coordinator.session.inprocess import run_in_process
from coordinator.session.slam_experiment import (
    benchmark_robot,
    default_data_dir,
    effective_filter,
    set_options,
    supervisor_options,
)
from coordinator.session.slam_log_scenarios import ReadLog, read_log, slam_log_scenario


def session(path: Path, seed: int, scans: int | None, particles: int,
            supervisor: dict[str, Any] | None = None, noise_scale: float = 1.0,
            read: ReadLog | None = None, robot: dict[str, Any] | None = None
            ) -> dict[str, Any]:
    """One seed's session; `read`: the log already read (`read_log`), else it is read;
    `robot`: further robot agent config (its user keys, `filter` among them), for the
    JISA run and the autonomous re-run alike."""
    base = OdometryNoise()
    noise = OdometryNoise(*(noise_scale * getattr(base, f.name) for f in fields(base)))
    sc = slam_log_scenario("jisa", path, scans, particles=particles, read=read,
                           supervisor=supervisor, noise=noise, robot=robot)
    t0 = time.perf_counter()
    res = run_in_process(sc, seed)
    wall = time.perf_counter() - t0
    s = sc.summarize["slam"](res.events)
    auto = s["autonomous"] or {}
    return {"log": path.name, "seed": seed, "particles": particles, "reason": res.reason,
            "sim_seconds": round(res.sim_ns / 1e9, 1), "wall_seconds": round(wall, 1),
            "scans": s["scans"], "ate_rmse_m": s["ate_rmse_m"],
            "autonomous_ate_rmse_m": auto.get("ate_rmse_m"),
            "success": s["success"], "autonomous_success": auto.get("success"),
            "revisit_worst_trans_m": s["revisit_worst_trans_m"],
            "autonomous_revisit_worst_trans_m": auto.get("revisit_worst_trans_m"),
            "requests": s["requests"].get(POSE_ESTIMATION, 0),
            "edits": s["decisions"].get(f"{POSE_ESTIMATION}:edit", 0),
            "unasked_corrections": s["interventions"].get("robot.correct_pose", 0),
            "supervisor_busy_s": s["supervisor_busy_s"], "supervisor": supervisor or {},
            "noise_scale": noise_scale, "filter": effective_filter(robot),
            "robot_config": {k: v for k, v in (robot or {}).items() if k != "filter"},
            "summary": s}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--log", default="freiburg-101-corrected.log.gz",
                    help="a log file, or the name of one in the shared SLAM data directory")
    ap.add_argument("--seeds", default="0,1,2,3,4,5,6,7,8",
                    help="comma-separated session seeds; the gain of one rule over another "
                         "on this log is smaller than what one seed moves, so the default "
                         "is nine")
    ap.add_argument("--jobs", type=int, default=1,
                    help="sessions in parallel, each in its own process (the figures do "
                         "not depend on it; the wall times do)")
    ap.add_argument("--scans", type=int, default=None, help="only the log's first N scans")
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--noise-scale", type=float, default=1.0,
                    help="a corrected log's synthesised odometry noise, times the default")
    ap.add_argument("--supervisor", action="append", default=[], metavar="KEY=VALUE",
                    help="a further simulated supervisor config key, VALUE as JSON, e.g. "
                         "judge='\"map\"' or correction_error_m=0.02 (repeatable)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="another SlamConfig field for the robot's filter, VALUE as JSON, "
                         "e.g. graze_margin=1 (repeatable)")
    ap.add_argument("--robot", action="append", default=[], metavar="KEY=VALUE",
                    help="a robot config key a session may set (jisa launch --robot), VALUE "
                         "as JSON, e.g. learn_from_answers=true (repeatable)")
    args = ap.parse_args()
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        raise SystemExit(f"error: --seeds must be comma-separated integers, got "
                         f"{args.seeds!r}") from None
    if args.jobs < 1:
        raise SystemExit(f"error: --jobs must be at least 1, got {args.jobs}")
    try:
        supervisor = supervisor_options(args.supervisor, "--supervisor")
        robot = benchmark_robot(None, set_options(args.set), args.robot)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None
    path = Path(args.log)
    if not path.exists():
        path = default_data_dir() / args.log
    read = read_log(path)  # once: every seed plays the same file
    rows = []
    print(f"{'log':32s} seed  ATE jisa  ATE auto  success j/a  worst revisit j/a  "
          f"req  edits  unasked  busy s  sim s  wall s")
    run = partial(session, path, scans=args.scans, particles=args.particles,
                  supervisor=supervisor, noise_scale=args.noise_scale, read=read, robot=robot)
    jobs = min(args.jobs, len(seeds))
    with ProcessPoolExecutor(jobs) if jobs > 1 else nullcontext() as pool:
        # in seed order either way; in processes, every session is queued at once
        results = pool.map(run, seeds) if pool is not None else map(run, seeds)
        try:
            for seed, r in zip(seeds, results, strict=True):
                rows.append(r)
                print(f"{r['log']:32s} {seed:4d}  {r['ate_rmse_m']:8.4f}  "
                      f"{r['autonomous_ate_rmse_m']:8.4f}  "
                      f"{r['success']!s:>5}/{r['autonomous_success']!s:<5}"
                      f"  {r['revisit_worst_trans_m']}/{r['autonomous_revisit_worst_trans_m']}  "
                      f"{r['requests']:4d}  {r['edits']:5d}  {r['unasked_corrections']:7d}  "
                      f"{r['supervisor_busy_s']:6.1f}  "
                      f"{r['sim_seconds']:5.0f}  {r['wall_seconds']:6.1f}", flush=True)
        except BaseException:
            if pool is not None:  # a failed session ends the run: drop the queued ones
                pool.shutdown(cancel_futures=True)
            raise
    better = sum(r["ate_rmse_m"] < r["autonomous_ate_rmse_m"] for r in rows)
    print(f"mean ATE jisa {statistics.fmean(r['ate_rmse_m'] for r in rows):.4f} m, "
          f"autonomous {statistics.fmean(r['autonomous_ate_rmse_m'] for r in rows):.4f} m; "
          f"jisa lower on {better} of {len(rows)} seeds, worst jisa "
          f"{max(r['ate_rmse_m'] for r in rows):.4f} m")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1, default=str))


if __name__ == "__main__":
    main()
