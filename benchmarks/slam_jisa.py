"""Collaborative SLAM sessions, autonomous vs JISA, run in-process (the same reducers,
shells and lockstep rounds as `jisa launch`, without Zenoh): success, map F1, ATE,
requests and the time to a complete map, side by side.

    python benchmarks/slam_jisa.py --world arena --sets C30 --seeds 0,1,2
    python benchmarks/slam_jisa.py --world loop --sets A5,A50,A100,B5,B50,B100,C5,C50,C100
    python benchmarks/slam_jisa.py --world loop --sets C5 --single-stage   # earlier filter
    python benchmarks/slam_jisa.py --world loop --sets C5 --no-fixed-beams   # motion-prior round
    python benchmarks/slam_jisa.py --world loop --sets C5 --no-motion-prior --no-fixed-beams
                                                                  # two-stage round
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from agents.robot.experiment import robot_config
from coordinator.slam_session import run_slam_session

run = run_slam_session


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--world", default="arena")
    ap.add_argument("--sets", default="C30", help="laser set letter + particles, e.g. A50,C30")
    ap.add_argument("--modes", default="autonomous,jisa")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--json", type=Path, default=None)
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
    a = ap.parse_args()
    robot = robot_config(not a.single_stage, not a.no_motion_prior, not a.no_fixed_beams,
                         not a.no_between_prior)
    rows = []
    for st in a.sets.split(","):
        for mode in a.modes.split(","):
            for seed in (int(x) for x in a.seeds.split(",")):
                r = run(a.world, mode, st[0], int(st[1:]), seed, robot=robot)
                r["single_stage"] = a.single_stage
                r["motion_prior"] = not a.no_motion_prior
                r["fixed_beams"] = not a.no_fixed_beams
                r["between_prior"] = not a.no_between_prior
                rows.append(r)
                print(json.dumps({k: r[k] for k in (
                    "world", "mode", "set", "seed", "success", "robot_map_f1",
                    "global_map_f1", "ate_rmse_m", "requests", "pose_changed_fraction",
                    "interventions", "sim_seconds", "wall_seconds",
                    "revisit_worst_trans_m", "revisit_worst_rot_deg", "judged_on",
                    "online_success", "online_revisit_worst_trans_m")}), flush=True)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
