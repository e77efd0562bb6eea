"""How far the pose climb moves a pose that is already right (the matcher's bias), and
where the filter's whole match brings a pose that starts off it (its precision).

On each log, one map is built from the ground-truth poses (no filter, no noise), and
at every scan that would be a full update (1 m or 0.5 rad since the last):

- **drag**: the pose climb the filter keeps (the second, finer climb without the
  free-cell test) starts from the true pose in the map of the scans before it. A
  matcher without bias would stay put on average; the mean displacement along the
  robot's heading, per update, is the drag that adds up to drift along a corridor.
  Both ways of scoring the second climb are measured: every beam, and only the beams
  that find an occupied cell where the climb starts (``SlamConfig.refine_fixed_beams``).
- **capture**: the filter's match (``scan_matcher.match``: the climb with the
  free-cell test, then the second climb; with ``SlamConfig.line_refine``, the default,
  then ``scan_matcher.refine_lines``, as the filter refines every match before fusing
  it with the motion prior) starts from the true pose moved along the
  heading by each of ``--offsets`` (m), and turned by each of ``--turns`` (degrees).
  Reported: where it ends along the heading (mean, signed: the match's bias; mean
  absolute: its precision), and its heading error (mean absolute; and signed, over
  the turned starts, which come in pairs either side of the truth: the heading's
  bias, with its standard error over the updates, so that a bias can be told from
  chance; the per-update spread and its lag-1 correlation).

    python benchmarks/slam_drag.py                          # loop stand-ins + Freiburg
    python benchmarks/slam_drag.py --logs loop-180 --json out.json
    python benchmarks/slam_drag.py --set sigma=0.0025       # another SlamConfig

Prints one row per log and writes ``benchmarks/results/slam-drag.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from slam_logs import FREIBURG, STAND_INS, write_stand_in

from agents.robot.motion_model import relative_motion
from agents.robot.rbpf import RBPF, draw_scan
from agents.robot.scan_matcher import Beams, KernelField, match, optimize, refine_lines
from agents.sim.carmen import read_carmen
from coordinator.session import slam_experiment as experiment

RESULTS = Path(__file__).resolve().parent / "results"


def _starts(pose: np.ndarray, offsets: list[float], turns: list[float]) -> np.ndarray:
    """The true pose moved along its heading by each offset (m), then turned by each
    turn (degrees)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    moved = [[pose[0] + o * c, pose[1] + o * s, pose[2]] for o in offsets]
    turned = [[pose[0], pose[1], pose[2] + math.radians(t)] for t in turns]
    return np.array(moved + turned, dtype=np.float64)


def drag(path: Path, offsets: list[float], turns: list[float],
         options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Mean forward / lateral displacement (cm per update) and mean distance of the
    true-pose climb, every beam against fixed beams; where the filter's match ends
    from each start off the true pose."""
    log = read_carmen(path, noise_seed=0)
    assert log.ground_truth is not None, f"{path} has no ground truth"
    truth = log.ground_truth
    cfg = experiment.config_for(1, None, options=options)
    fine = cfg.refine_steps()
    ends: list[np.ndarray] = []  # per update: (starts, 2) along-heading m, heading rad
    slam = RBPF(cfg, seed=0, initial_pose=(float(truth[0, 0]), float(truth[0, 1]),
                                           float(truth[0, 2])))
    moves: dict[bool, list[np.ndarray]] = {False: [], True: []}
    last = None
    for scan, pose in zip(log.scans, truth, strict=True):
        if last is not None:
            step = relative_motion(last, pose)
            if (math.hypot(step[0], step[1]) < cfg.linear_update
                    and abs(step[2]) < cfg.angular_update):
                continue
            beams = Beams.from_scan(scan.ranges, scan.angles, cfg)
            field = KernelField.of(slam.maps, cfg).without_free_test()
            for fixed in (False, True):
                found, _ = optimize(field, pose[None, :], beams, fine, fixed_beams=fixed)
                moves[fixed].append(relative_motion(pose, found[0])[:2])
            starts = _starts(pose, offsets, turns)
            owners = np.zeros(len(starts), dtype=np.int64)
            full = KernelField.of(slam.maps, cfg)
            found, _, _ = match(full, starts, beams, cfg, particles=owners)
            if cfg.line_refine:  # as the filter refines every match before the fusion
                found, _ = refine_lines(full, found, beams, cfg, owners)
            ends.append(relative_motion(pose, found)[:, [0, 2]])
        # The scan drawn at its true pose (the filter's own map update, one particle).
        draw_scan(slam.maps, scan, pose[None, :].astype(np.float64), cfg)
        last = pose
    out: dict[str, Any] = {"updates": len(moves[False])}
    for fixed, name in ((False, "every_beam"), (True, "fixed_beams")):
        m = np.array(moves[fixed])
        out[name] = {"forward_cm": round(float(m[:, 0].mean()) * 100, 3),
                     "lateral_cm": round(float(m[:, 1].mean()) * 100, 3),
                     "distance_cm": round(float(np.hypot(m[:, 0], m[:, 1]).mean()) * 100, 3)}
    e = np.array(ends)  # (updates, starts, 2)
    out["capture"] = {
        "along": {f"{o:+.2f}": {"end_mean_cm": round(float(e[:, i, 0].mean()) * 100, 3),
                                "end_abs_cm": round(float(np.abs(e[:, i, 0]).mean()) * 100, 3)}
                  for i, o in enumerate(offsets)},
        "turn": {f"{t:+.1f}": {"end_abs_deg": round(float(np.degrees(np.abs(
            e[:, len(offsets) + i, 1])).mean()), 3)} for i, t in enumerate(turns)},
    }
    near = [f"{o:+.2f}" for o in offsets if abs(o) <= 0.05 + 1e-9]
    out["capture"]["near_bias_cm"] = round(float(np.mean(
        [out["capture"]["along"][k]["end_mean_cm"] for k in near])), 3) if near else None
    out["capture"]["turn_abs_deg"] = round(float(np.degrees(np.abs(
        e[:, len(offsets):, 1])).mean()), 3) if turns else None
    out["capture"]["turn_mean_deg"] = round(float(np.degrees(
        e[:, len(offsets):, 1]).mean()), 4) if turns else None
    if turns and len(e) > 2:
        # Per update, the heading error averaged over the turned starts: its spread, the
        # standard error of its mean (is the signed mean a bias or chance?) and how much
        # one update's error says of the next's (lag-1 correlation).
        per = np.degrees(e[:, len(offsets):, 1]).mean(axis=1)
        sd = float(per.std(ddof=1))
        out["capture"]["turn_sd_deg"] = round(sd, 4)
        out["capture"]["turn_mean_se_deg"] = round(sd / math.sqrt(len(per)), 4)
        out["capture"]["turn_lag1"] = round(float(np.corrcoef(per[:-1], per[1:])[0, 1]), 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--logs", default=",".join([*STAND_INS, "freiburg"]))
    ap.add_argument("--json", type=Path, default=RESULTS / "slam-drag.json")
    ap.add_argument("--offsets", default="-0.2,-0.1,-0.05,0.05,0.1,0.2",
                    help="capture: starts moved along the heading by these (m)")
    ap.add_argument("--turns", default="-2,-1,-0.5,0.5,1,2",
                    help="capture: starts turned by these (degrees); give them in pairs "
                         "either side of 0, or the signed mean is not the bias")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a SlamConfig field, e.g. sigma=0.0025 (repeatable)")
    args = ap.parse_args()
    offsets = [float(v) for v in args.offsets.split(",") if v.strip()]
    turns = [float(v) for v in args.turns.split(",") if v.strip()]
    try:
        options = experiment.set_options(args.set)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None
    rows: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in [n.strip() for n in args.logs.split(",") if n.strip()]:
            if name == "freiburg":
                path = experiment.default_data_dir() / FREIBURG
                if not path.exists():
                    print(f"skipping freiburg: {path.name} not found", file=sys.stderr)
                    continue
            elif name in STAND_INS:
                path = write_stand_in(name, Path(tmp))
            else:
                raise SystemExit(f"unknown log {name!r}; choose from "
                                 f"{', '.join([*STAND_INS, 'freiburg'])}")
            rows[name] = drag(path, offsets, turns, options)
            r = rows[name]
            cap = r["capture"]
            print(f"{name:15} {r['updates']:4d} updates  forward cm/update: every beam "
                  f"{r['every_beam']['forward_cm']:+.2f}, fixed beams "
                  f"{r['fixed_beams']['forward_cm']:+.2f};  mean distance "
                  f"{r['every_beam']['distance_cm']:.2f} / {r['fixed_beams']['distance_cm']:.2f}"
                  f";  match from off the pose: ends {cap['near_bias_cm']} cm along "
                  f"(starts within 5 cm), heading error {cap['turn_abs_deg']} deg "
                  f"(signed mean {cap['turn_mean_deg']}, standard error "
                  f"{cap.get('turn_mean_se_deg')}; per update sd {cap.get('turn_sd_deg')}, "
                  f"lag-1 correlation {cap.get('turn_lag1')})", flush=True)
            for key, v in cap["along"].items():
                print(f"    start {key} m along: ends {v['end_mean_cm']:+.2f} cm "
                      f"(|.| {v['end_abs_cm']:.2f})")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"logs": rows, "offsets_m": offsets, "turns_deg": turns,
                                     "options": options}, indent=2, sort_keys=True) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
