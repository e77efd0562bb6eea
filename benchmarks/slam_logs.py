"""The SLAM core on corrected CARMEN logs: the shared Freiburg log plus simulated
stand-ins for the office logs we do not have (Intel, ACES, MIT CSAIL, fr079).

Each stand-in is a simulated run written as a *corrected* CARMEN log
(``SimRun.carmen_lines()``: ground truth in the pose fields), thinned to one scan
per ``spacing`` m or 0.5 rad of true motion as such logs are, and read back through
``read_carmen`` with the default odometry noise model, exactly as ``jisa slam run
LOG`` does (GMapping's 80 m ranges, default config). The world noise (range noise,
the simulated drive) uses simulation seed 0, so a stand-in is one fixed log;
``--noise-seeds`` draw the synthesised odometry.

    python benchmarks/slam_logs.py                      # all logs, noise seeds 0,1,2
    python benchmarks/slam_logs.py --logs loop-180 --noise-seeds 0 --jobs 2
    python benchmarks/slam_logs.py --speed              # + loop set C speed, 30/100 particles
    python benchmarks/slam_logs.py --set unbiased_refine=false   # the single-stage filter
    python benchmarks/slam_logs.py --odometry-noise 0,0,0,0      # perfect odometry
    python benchmarks/slam_logs.py --logs corridors-180 --noise-seeds 0,1,2 --set graze_margin=1 \
        --baseline benchmarks/results/slam-heading-drift-offsets.json   # paired by seed

Prints one row per log (mean over noise seeds, worst seed in brackets), then where
the heading and the position went wrong (``metrics.leg_headings`` and ``leg_offsets``:
the error each straight leg of the true path took on, and each turn; the position's
along and across the leg), and writes every run's figures to
``benchmarks/results/slam-logs.json`` (``--json``; per run ``heading_legs`` and
``position_legs``).
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import statistics
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.robot import metrics
from agents.sim.carmen import OdometryNoise
from agents.sim.lidar import Lidar
from agents.sim.scenarios import scenario, simulate
from coordinator.session import slam_experiment as experiment
from coordinator.session.run_comparison import load_runs, paired_differences

FREIBURG = "freiburg-101-corrected.log.gz"
RESULTS = Path(__file__).resolve().parent / "results"


@dataclass(frozen=True)
class StandIn:
    """A simulated corrected log: world, scanner, thinning."""

    world: str
    beams: int
    max_range: float
    no_return: float  # what a beam that hits nothing reports (SICK at 80 m: 81.91)
    spacing: float  # metres of true motion between kept scans
    range_noise_std: float = 0.015
    sim_seed: int = 0

    def lines(self) -> list[str]:
        lidar = Lidar(beams=self.beams, max_range=self.max_range,
                      range_noise_std=self.range_noise_std, no_return=self.no_return)
        run = simulate(scenario(self.world), "C", self.sim_seed, lidar=lidar)
        return run.subsampled(self.spacing).carmen_lines(corrected=True)


STAND_INS: dict[str, StandIn] = {
    # ACES-like: 2.4 m corridors around a 50 x 35 m block, SICK at 80 m, one scan per metre.
    "loop-180": StandIn("loop", 180, 80.0, 81.91, 1.0),
    # The same building, one scan per 0.5 m.
    "loop-180-0.5m": StandIn("loop", 180, 80.0, 81.91, 0.5),
    # 361 beams at 0.5 degrees, a 50 m scanner whose misses read 50.0 (no flag in FLASER).
    "loop-361-50m": StandIn("loop", 361, 50.0, 50.0, 0.75),
    # The paper's arena (Region I room, narrow exit, corridor and glass room beyond).
    "arena-180": StandIn("arena", 180, 80.0, 81.91, 0.75),
    # Long bare corridors: a 64 x 56 m loop with cross corridors, SICK at 80 m, one scan
    # per metre (docs/results/slam-corridors.md). Not in the default --logs.
    "corridors-180": StandIn("corridors", 180, 80.0, 81.91, 1.0),
    # The same loop driven clockwise: a bias that follows the side of the walls flips
    # sign here (docs/results/slam-heading-drift.md). Not in the default --logs.
    "corridors-cw-180": StandIn("corridors-cw", 180, 80.0, 81.91, 1.0),
    # Intel-like: an office floor of many small rooms either side of a corridor loop,
    # SICK at 80 m, one scan per 0.5 m; no setting was chosen on it. Not in the default
    # --logs.
    "offices-180": StandIn("offices", 180, 80.0, 81.91, 0.5),
}
#: The shared real corrected logs by name (``--logs``), in the SLAM data directory.
REAL_LOGS = {"freiburg": FREIBURG, "freiburg-079": "freiburg-079-corrected.log.gz"}
#: What ``--logs`` runs by default (the earlier studies' set).
DEFAULT_LOGS = ("loop-180", "loop-180-0.5m", "loop-361-50m", "arena-180", "freiburg")


def write_stand_in(name: str, directory: Path) -> Path:
    path = directory / f"{name}.log.gz"
    with gzip.open(path, "wt") as f:
        f.write("\n".join(STAND_INS[name].lines()) + "\n")
    return path


def one_run(args: tuple[str, str, int, int, bool, dict[str, Any], OdometryNoise | None]
            ) -> dict[str, Any]:
    name, path, particles, noise_seed, climb_free_test, options, noise = args
    res = experiment.run_log(Path(path), particles, None, 0, noise_seed,
                             climb_free_test=climb_free_test, options=options, noise=noise)
    fig = dict(res.figures)
    fig["log"] = name
    if res.trajectory is not None and res.reference is not None:
        legs = metrics.leg_headings(res.trajectory, res.reference)
        fig["heading_legs"] = _rounded(vars(legs))
        fig["position_legs"] = _rounded(vars(metrics.leg_offsets(
            res.trajectory, res.reference, legs.legs)))
    return fig


def _rounded(figures: dict[str, Any]) -> dict[str, Any]:
    """A leg metric's fields for the JSON: the legs as they are, figures to 4 places."""
    return {k: v if k == "legs" else round(v, 4) if isinstance(v, float)
            else [round(x, 4) for x in v] for k, v in figures.items()}


def leg_summary(runs: list[dict[str, Any]]) -> str:
    """One line on where the runs' heading went wrong (``metrics.leg_headings``): the
    mean heading error a leg took on, how many legs took it on to each side, and the
    mean absolute change at a turn."""
    legs = [r["heading_legs"] for r in runs if "heading_legs" in r]
    drift = [d for x in legs for d in x["drift_deg"]]
    turns = [abs(t) for x in legs for t in x["turns_deg"]]
    if not drift:
        return "no ground truth: no heading per leg"
    pos = [r["position_legs"] for r in runs if "position_legs" in r]

    def mean_abs(key: str) -> float:
        values = [abs(v) for x in pos for v in x[key]]
        return statistics.fmean(values) if values else 0.0

    return (f"heading per leg: mean drift {statistics.fmean(drift):+.3f} deg "
            f"({sum(d < 0 for d in drift)} legs negative, {sum(d > 0 for d in drift)} "
            f"positive), mean |change| at a turn "
            f"{statistics.fmean(turns) if turns else 0.0:.3f} deg\n"
            f"position per leg: mean |change| along {mean_abs('along_m'):.3f} m, across "
            f"{mean_abs('cross_m'):.3f} m; at a turn along {mean_abs('turn_along_m'):.3f} "
            f"m, across {mean_abs('turn_cross_m'):.3f} m")


def _noise_model(text: str) -> OdometryNoise:
    """``G,F,RG,RF`` (``--odometry-noise``); ValueError for anything else."""
    parts = text.split(",")
    try:
        gain, floor, rot_gain, rot_floor_deg = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"--odometry-noise {text!r}: four comma-separated numbers, "
                         "e.g. 0.05,0.01,0.05,0.2") from None
    if min(gain, floor, rot_gain, rot_floor_deg) < 0:
        raise ValueError(f"--odometry-noise {text!r}: no negative noise")
    return OdometryNoise(gain, floor, rot_gain, math.radians(rot_floor_deg))


def speed(particles: int, options: dict[str, Any] | None = None) -> list[float]:
    """updates/s of the loop scenario, set C, 180 beams, seeds 0, 1, 2 (the issue's)."""
    return [experiment.run_scenario("loop", particles, "C", s, options=options).figures[
        "updates_per_s"] for s in range(3)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--logs", default=",".join(DEFAULT_LOGS),
                    help=f"comma-separated, of {', '.join([*STAND_INS, *REAL_LOGS])}")
    ap.add_argument("--noise-seeds", default="0,1,2")
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--jobs", type=int, default=1,
                    help="parallel runs, each in its own process (timings suffer)")
    ap.add_argument("--speed", action="store_true",
                    help="also time the loop scenario (set C) at 30 and 100 particles")
    ap.add_argument("--json", type=Path, default=RESULTS / "slam-logs.json")
    ap.add_argument("--no-climb-free-test", action="store_true",
                    help="leave the free-cell test out of the hill climb (SlamConfig)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="another SlamConfig field, e.g. unbiased_refine=true (repeatable)")
    ap.add_argument("--odometry-noise", default=None, metavar="G,F,RG,RF",
                    help="the synthesised odometry's noise model instead of the issue's "
                         "(0.05,0.01,0.05,0.2): translation gain and floor (m), rotation "
                         "gain and floor (degrees); 0,0,0,0 is perfect odometry, which "
                         "shows what the scan matching alone adds")
    ap.add_argument("--baseline", type=Path, default=None, metavar="FILE",
                    help="an earlier result file of this benchmark (e.g. the default's): "
                         "per log, the ATE and RPE10 minus its runs on the same noise "
                         "seeds, with the standard error of the mean difference")
    a = ap.parse_args()
    try:
        options = experiment.set_options(a.set)
        noise = None if a.odometry_noise is None else _noise_model(a.odometry_noise)
        baseline = None if a.baseline is None else load_runs(a.baseline)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None
    names = [n.strip() for n in a.logs.split(",") if n.strip()]
    seeds = [int(s) for s in a.noise_seeds.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        paths: dict[str, str] = {}
        for name in names:
            if name in REAL_LOGS:
                p = experiment.default_data_dir() / REAL_LOGS[name]
                if not p.is_file():
                    print(f"shared log not found in {experiment.default_data_dir()}: skipped")
                    continue
                paths[name] = str(p)
            elif name in STAND_INS:
                paths[name] = str(write_stand_in(name, Path(tmp)))
            else:
                raise SystemExit(f"error: unknown log {name!r}")
        jobs = [(n, paths[n], a.particles, s, not a.no_climb_free_test, options, noise)
                for n in paths for s in seeds]
        # Each run in a fresh process, so that its peak_rss_mib is its own.
        with ProcessPoolExecutor(a.jobs, max_tasks_per_child=1) as pool:
            runs = list(pool.map(one_run, jobs))
    for r in runs:
        print(json.dumps({k: r.get(k) for k in (
            "log", "noise_seed", "scans", "updates", "ate_rmse_m", "rpe10_trans_m",
            "rpe10_rot_deg", "odom_ate_rmse_m", "odom_rpe10_trans_m", "updates_per_s",
            "digest")}), flush=True)
    header = (f"{'log':<15} {'beams':>5} {'scans':>5} {'ATE m':>14} {'RPE10 m':>14} "
              f"{'RPE10 deg':>9} {'odom ATE':>8} {'odom RPE10':>10} {'upd/s':>6}")
    print(header)
    for name in paths:
        rs = [r for r in runs if r["log"] == name]
        def mean(k: str, rs: list[dict[str, Any]] = rs) -> float:
            return statistics.fmean(float(r[k]) for r in rs)
        def worst(k: str, rs: list[dict[str, Any]] = rs) -> float:
            return max(float(r[k]) for r in rs)
        print(f"{name:<15} {rs[0]['beams']:>5} {rs[0]['scans']:>5} "
              f"{mean('ate_rmse_m'):>6.3f} ({worst('ate_rmse_m'):.3f}) "
              f"{mean('rpe10_trans_m'):>6.3f} ({worst('rpe10_trans_m'):.3f}) "
              f"{mean('rpe10_rot_deg'):>9.2f} {mean('odom_ate_rmse_m'):>8.2f} "
              f"{mean('odom_rpe10_trans_m'):>10.3f} "
              f"{statistics.median(float(r['updates_per_s']) for r in rs):>6.1f}")
        for line in leg_summary(rs).splitlines():
            print(f"{'':<15} {line}")
    out: dict[str, Any] = {"particles": a.particles, "noise_seeds": seeds, "options": options,
                           "odometry_noise": None if noise is None else vars(noise),
                           "stand_ins": {n: vars(STAND_INS[n]) for n in paths
                                         if n in STAND_INS},
                           "runs": runs}
    if baseline is not None:
        paired = [pair for figure in ("ate_rmse_m", "rpe10_trans_m")
                  for pair in paired_differences(runs, baseline, figure)]
        print(f"against {a.baseline.name}, seed by seed:" if paired else
              f"{a.baseline.name} has no run of these logs with these noise seeds: "
              f"not compared")
        for pair in paired:
            print(f"  {pair.line()}")
        out["baseline"] = {"file": a.baseline.name, "paired": [vars(pair) for pair in paired]}
    if a.speed:
        out["speed_updates_per_s"] = {}
        for n in (30, 100):
            ups = speed(n, options)
            out["speed_updates_per_s"][str(n)] = {"runs": ups, "median": statistics.median(ups)}
            print(f"loop set C, {n} particles: updates/s {ups}, median {statistics.median(ups)}")
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(out, indent=1, default=str) + "\n")
    print(f"wrote {a.json.name}")


if __name__ == "__main__":
    main()
