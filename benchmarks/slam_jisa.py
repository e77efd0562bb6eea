"""Collaborative SLAM sessions, autonomous vs JISA, run in-process (the same reducers,
shells and lockstep rounds as `jisa launch`, without Zenoh): success, map F1, ATE,
requests and the time to a complete map, side by side.

    python benchmarks/slam_jisa.py --world arena --sets C30 --seeds 0,1,2
    python benchmarks/slam_jisa.py --world loop --sets A5,A50,A100,B5,B50,B100,C5,C50,C100
    python benchmarks/slam_jisa.py --world loop --sets C5 --set line_normal_span=1
                                                  # the line-refinement round (any SlamConfig field)
    python benchmarks/slam_jisa.py --world loop --sets C5 --no-line-refine  # between-scan prior
    python benchmarks/slam_jisa.py --world loop --sets C5 --single-stage   # earlier filter
    python benchmarks/slam_jisa.py --world loop --sets C5 --no-fixed-beams   # motion-prior round
    python benchmarks/slam_jisa.py --world loop --sets C5 --no-motion-prior --no-fixed-beams
                                                                  # two-stage round
    python benchmarks/slam_jisa.py --world loop --sets A5,A50,A100,B5,B50,B100,C5,C50,C100 \
        --cluster ray     # the 27-configuration grid as Ray tasks (docs/cluster.md)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from coordinator.session.harness import SlamSessionCell, run_slam_session_cell
from coordinator.session.slam_experiment import (
    benchmark_robot,
    effective_filter,
    robot_config,
    set_options,
    supervisor_options,
)
from coordinator.session.sweep import CLUSTERS, CellFailure, SweepError, run_cells


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--world", default="arena")
    ap.add_argument("--sets", default="C30", help="laser set letter + particles, e.g. A50,C30")
    ap.add_argument("--modes", default="autonomous,jisa")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--jobs", type=int, default=1,
                    help="sessions run in parallel, in order of the rows (timings suffer)")
    ap.add_argument("--cluster", choices=CLUSTERS, default="local",
                    help="ray: the sessions as Ray tasks, on the cluster at $RAY_ADDRESS or "
                         "on a local Ray (pip install 'jisa[cluster]'); the rows are the "
                         "same, in the same order (docs/cluster.md)")
    ap.add_argument("--single-stage", action="store_true",
                    help="the robot's filter without the second climb (earlier rounds)")
    ap.add_argument("--no-motion-prior", action="store_true",
                    help="the robot's climb from the drawn pose only, not fused with the "
                         "motion prior (with --no-fixed-beams: the two-stage round)")
    ap.add_argument("--no-fixed-beams", action="store_true",
                    help="the robot's second climb on every beam (the motion-prior round)")
    ap.add_argument("--no-between-prior", action="store_true",
                    help="the robot's motion prior from the last full update only (the "
                         "fixed-beam round)")
    ap.add_argument("--no-line-refine", action="store_true",
                    help="the robot's matches not refined along the scan's normals (the "
                         "between-scan prior round)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a further SlamConfig field for the robot's filter, e.g. "
                         "line_normal_span=1 (repeatable)")
    ap.add_argument("--robot", action="append", default=[], metavar="KEY=VALUE",
                    help="a robot agent config key (JSON value), e.g. degenerate_travel_m=10 "
                         "(repeatable)")
    ap.add_argument("--supervisor", action="append", default=[], metavar="KEY=VALUE",
                    help="a simulated-supervisor config key (JSON value), e.g. "
                         "judge='\"aligned\"' (answers in the robot's best-fit frame; "
                         "repeatable)")
    a = ap.parse_args()
    flags = robot_config(not a.single_stage, not a.no_motion_prior, not a.no_fixed_beams,
                         not a.no_between_prior, not a.no_line_refine)
    try:  # further SlamConfig fields over the flags', then the robot's own keys
        options = set_options(a.set)
        robot = benchmark_robot(flags, options, a.robot)
        supervisor = supervisor_options(a.supervisor, "--supervisor") or None
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None
    cells = [SlamSessionCell(a.world, mode, st[0], int(st[1:]), seed, robot,
                             supervisor=supervisor)
             for st in a.sets.split(",") for mode in a.modes.split(",")
             for seed in (int(x) for x in a.seeds.split(","))]
    rows = []
    with ProcessPoolExecutor(a.jobs) if a.jobs > 1 and a.cluster == "local" \
            else contextlib.nullcontext() as pool:
        results: Iterable[dict[str, Any]]
        if a.cluster == "ray":  # every session first, then the rows in cell order

            def progress(i: int, outcome: Any, done: int, total: int) -> None:
                said = outcome if isinstance(outcome, CellFailure) else f"{cells[i]} done"
                print(f"[{done}/{total}] {said}", file=sys.stderr, flush=True)

            try:
                results = run_cells(run_slam_session_cell, cells, "ray", progress)
            except SweepError as exc:  # Ray not installed, or cells that failed
                raise SystemExit(f"error: {exc}") from None
        elif pool is not None:
            results = pool.map(run_slam_session_cell, cells)
        else:
            results = map(run_slam_session_cell, cells)
        for r in results:
            r["single_stage"] = a.single_stage
            r["motion_prior"] = not a.no_motion_prior
            r["fixed_beams"] = not a.no_fixed_beams
            r["between_prior"] = not a.no_between_prior
            r["line_refine"] = not a.no_line_refine
            r["options"] = options
            r["robot_config"] = {k: v for k, v in (robot or {}).items() if k != "filter"}
            r["supervisor_config"] = supervisor
            r["filter"] = effective_filter(robot)
            rows.append(r)
            print(json.dumps({k: r[k] for k in (
                "world", "mode", "set", "seed", "success", "robot_map_f1",
                "global_map_f1", "global_map_f1_mapped", "ate_rmse_m", "anchored_rmse_m",
                "requests", "pose_changed_fraction", "robot_config",
                "supervisor_busy_s_per_mapping_min",
                "interventions", "sim_seconds", "wall_seconds",
                "revisit_worst_trans_m", "revisit_worst_rot_deg", "judged_on",
                "online_success", "online_revisit_worst_trans_m")}), flush=True)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
