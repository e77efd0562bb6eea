"""How far the pose climb moves a pose that is already right: the matcher's bias.

On each log, one map is built from the ground-truth poses (no filter, no noise), and
at every scan that would be a full update (1 m or 0.5 rad since the last) the pose
climb the filter keeps (the second, finer climb without the free-cell test) starts
from the true pose in the map of the scans before it. A matcher without bias would
stay put on average; the mean displacement along the robot's heading, per update, is
the drag that adds up to drift along a corridor. Both ways of scoring the second
climb are measured: every beam, and only the beams that find an occupied cell where
the climb starts (``SlamConfig.refine_fixed_beams``).

    python benchmarks/slam_drag.py                          # loop stand-ins + Freiburg
    python benchmarks/slam_drag.py --logs loop-180 --json out.json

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

from agents.robot import experiment
from agents.robot.rbpf import RBPF, draw_scan
from agents.robot.scan_matcher import Beams, KernelField, optimize
from agents.sim.carmen import read_carmen

RESULTS = Path(__file__).resolve().parent / "results"


def drag(path: Path) -> dict[str, Any]:
    """Mean forward / lateral displacement (cm per update) and mean distance of the
    true-pose climb, every beam against fixed beams."""
    log = read_carmen(path, noise_seed=0)
    assert log.ground_truth is not None, f"{path} has no ground truth"
    truth = log.ground_truth
    cfg = experiment.config_for(1, None)
    fine = cfg.refine_steps()
    slam = RBPF(cfg, seed=0, initial_pose=(float(truth[0, 0]), float(truth[0, 1]),
                                           float(truth[0, 2])))
    moves: dict[bool, list[np.ndarray]] = {False: [], True: []}
    last = None
    for scan, pose in zip(log.scans, truth, strict=True):
        if last is not None:
            d = pose[:2] - last[:2]
            turn = abs((pose[2] - last[2] + math.pi) % (2 * math.pi) - math.pi)
            if math.hypot(*d) < cfg.linear_update and turn < cfg.angular_update:
                continue
            beams = Beams.from_scan(scan.ranges, scan.angles, cfg)
            field = KernelField.of(slam.maps, cfg).without_free_test()
            for fixed in (False, True):
                found, _ = optimize(field, pose[None, :], beams, fine, fixed_beams=fixed)
                c, s = math.cos(pose[2]), math.sin(pose[2])
                dx, dy = found[0, 0] - pose[0], found[0, 1] - pose[1]
                moves[fixed].append(np.array([c * dx + s * dy, -s * dx + c * dy]))
        # The scan drawn at its true pose (the filter's own map update, one particle).
        draw_scan(slam.maps, scan, pose[None, :].astype(np.float64), cfg)
        last = pose
    out: dict[str, Any] = {"updates": len(moves[False])}
    for fixed, name in ((False, "every_beam"), (True, "fixed_beams")):
        m = np.array(moves[fixed])
        out[name] = {"forward_cm": round(float(m[:, 0].mean()) * 100, 3),
                     "lateral_cm": round(float(m[:, 1].mean()) * 100, 3),
                     "distance_cm": round(float(np.hypot(m[:, 0], m[:, 1]).mean()) * 100, 3)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--logs", default=",".join([*STAND_INS, "freiburg"]))
    ap.add_argument("--json", type=Path, default=RESULTS / "slam-drag.json")
    args = ap.parse_args()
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
            rows[name] = drag(path)
            r = rows[name]
            print(f"{name:15} {r['updates']:4d} updates  forward cm/update: every beam "
                  f"{r['every_beam']['forward_cm']:+.2f}, fixed beams "
                  f"{r['fixed_beams']['forward_cm']:+.2f};  mean distance "
                  f"{r['every_beam']['distance_cm']:.2f} / {r['fixed_beams']['distance_cm']:.2f}",
                  flush=True)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"logs": rows}, indent=2, sort_keys=True) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
