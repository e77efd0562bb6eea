"""Robustness probes: the SLAM core on degraded versions of a corrected CARMEN log
(`agents.sim.log_probes`: fewer beams, fewer scans, a shorter or noisier scanner,
noisier odometry, the log backwards), each scored against the log's ground truth
with the default noise model, as `jisa slam run LOG` does.

    python benchmarks/slam_probes.py                          # the shared log, seeds 0,1
    python benchmarks/slam_probes.py --log my-building.clf --noise-seeds 0,1,2 --jobs 2
    python benchmarks/slam_probes.py --probes half-beams,combined --set kernel_size=2

Prints one row per probe and seed (ATE, RPE10, odometry alone, the revisit test, and
whether the second SLAM round's targets ATE <= 0.10 m and RPE10 <= 0.08 m are met) and
writes every run's figures, and the targets they were judged by, to
``benchmarks/results/slam-probes.json`` (``--json``). Files written before the second
round's targets judged ``meets_targets`` by the first round's, 0.15 / 0.10 m, and carry
no ``targets``.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from rich.table import Table

from agents.robot.metrics import TARGET_ATE_M, TARGET_RPE10_M
from agents.sim.carmen import LaserRecord, build_log, read_records
from agents.sim.log_probes import PROBES
from coordinator.cli.tables import print_table
from coordinator.session import slam_experiment as experiment

FREIBURG = "freiburg-101-corrected.log.gz"
RESULTS = Path(__file__).resolve().parent / "results"


def one_run(args: tuple[str, list[LaserRecord], str, int, int, dict[str, Any]]
            ) -> dict[str, Any]:
    name, lasers, probe_name, particles, noise_seed, options = args
    probe = PROBES[probe_name]
    rng = np.random.default_rng(np.random.SeedSequence([noise_seed, 7]))
    log = build_log(probe.transform(lasers, rng), [], noise_seed=noise_seed, corrected=True,
                    noise=probe.noise)
    res = experiment.run_carmen(log, name, particles, None, 0, noise_seed, options=options)
    fig = dict(res.figures)
    fig["probe"] = probe_name
    fig["meets_targets"] = (fig["ate_rmse_m"] <= TARGET_ATE_M
                            and fig["rpe10_trans_m"] <= TARGET_RPE10_M)
    return fig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--log", type=Path, default=None,
                    help=f"a corrected CARMEN log (default: {FREIBURG} in the SLAM data "
                         "directory)")
    ap.add_argument("--probes", default=",".join(PROBES),
                    help=f"comma-separated, among {', '.join(PROBES)}")
    ap.add_argument("--noise-seeds", default="0,1")
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--jobs", type=int, default=1, help="parallel runs (timings suffer)")
    ap.add_argument("--json", type=Path, default=RESULTS / "slam-probes.json")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="another SlamConfig field, e.g. kernel_size=2 (repeatable)")
    a = ap.parse_args()
    log = a.log or experiment.default_data_dir() / FREIBURG
    if not log.is_file():
        sys.exit(f"error: no such log file: {log}")
    probes = [n.strip() for n in a.probes.split(",") if n.strip()]
    unknown = [n for n in probes if n not in PROBES]
    if unknown or not probes:
        sys.exit(f"error: unknown probe(s) {unknown}; choose among {', '.join(PROBES)}")
    try:
        seeds = [int(s) for s in a.noise_seeds.split(",")]
    except ValueError:
        sys.exit(f"error: --noise-seeds takes comma-separated integers, not {a.noise_seeds!r}")
    try:
        options = experiment.set_options(a.set)
    except ValueError as exc:
        sys.exit(f"error: {exc}")
    lasers, odoms = read_records(log)  # read once; each run transforms its own copy
    if not build_log(lasers, odoms).corrected:
        sys.exit(f"error: {log.name} is not a corrected log (its pose and odometry "
                 "fields differ): the probes need its poses as ground truth")
    jobs = [(log.name, lasers, p, a.particles, s, options) for p in probes for s in seeds]
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as pool:
            runs = list(pool.map(one_run, jobs))
    else:
        runs = []
        for j in jobs:
            runs.append(one_run(j))
            print(f"{j[2]} noise seed {j[4]}: ATE {runs[-1]['ate_rmse_m']:.3f} m", flush=True)
    table = Table(title=f"robustness probes on {log.name}, {a.particles} particles")
    for col in ("probe", "noise seed", "beams", "scans", "ATE m", "RPE10 m", "odom ATE m",
                "success", "targets met"):
        table.add_column(col, justify="left" if col == "probe" else "right")
    for r in runs:
        table.add_row(r["probe"], str(r["noise_seed"]), str(r["beams"]), str(r["scans"]),
                      f"{r['ate_rmse_m']:.3f}", f"{r['rpe10_trans_m']:.3f}",
                      f"{r['odom_ate_rmse_m']:.2f}", str(r["success"]),
                      "yes" if r["meets_targets"] else "NO")
    print_table(table)
    met = sum(r["meets_targets"] for r in runs)
    print(f"targets (ATE <= {TARGET_ATE_M} m, RPE10 <= {TARGET_RPE10_M} m) met in "
          f"{met}/{len(runs)} runs")
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps({"log": log.name, "particles": a.particles,
                                  "noise_seeds": seeds, "options": options,
                                  "targets": {"ate_rmse_m": TARGET_ATE_M,
                                              "rpe10_trans_m": TARGET_RPE10_M},
                                  "runs": runs},
                                 indent=1, default=str) + "\n")
    print(f"wrote {a.json.name}")


if __name__ == "__main__":
    main()
