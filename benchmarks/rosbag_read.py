"""How fast, and in how much memory, `jisa slam run BAG` reads a long ROS 2 bag.

Writes a synthetic rosbag2 recording of a modern scanner (``--scans`` scans of
``--beams`` beams over 270 degrees at 40 Hz, odometry at 100 Hz, MCAP storage), then
reads it with the bag player (`agents.sim.rosbag.read_rosbag`) ``--runs`` times, each in a
fresh process so that its peak RSS is its own; prints each run and the medians, and
writes them as JSON.

    python benchmarks/rosbag_read.py                       # 20000 scans of 1081 beams
    python benchmarks/rosbag_read.py --scans 5000 --runs 3 --json out.json
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SCAN_HZ, ODOM_HZ = 40, 100

#: Run in a fresh process: read the bag, print scans, seconds and peak RSS (MiB).
READ = """
import resource, sys, time
t = time.perf_counter()
from agents.sim.rosbag import read_rosbag
bag = read_rosbag(sys.argv[1])
print(len(bag.log.scans), time.perf_counter() - t,
      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
"""


def write(path: Path, scans: int, beams: int) -> None:
    """The synthetic bag: a robot driving straight at 0.1 m/s past walls 3-4 m away."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from bus_schema.slam import SlamScan
    from viewer.ros2 import Messages, typestore

    store = typestore()
    m = Messages(store.types)
    rng = np.random.default_rng(0)
    step = math.radians(270) / (beams - 1)
    s = 1_000_000_000
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        scan_c = w.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=store)
        odom_c = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        k_odom = 0
        for k in range(scans):
            ns = s + k * s // SCAN_HZ
            while s + k_odom * s // ODOM_HZ <= ns + s // SCAN_HZ:
                at = s + k_odom * s // ODOM_HZ
                pose = (0.1 * k_odom / ODOM_HZ, 0.0, 0.0)
                w.write(odom_c, at, store.serialize_cdr(m.odometry(at, pose),
                                                        "nav_msgs/msg/Odometry"))
                k_odom += 1
            ranges = 3.0 + rng.random(beams)
            body = SlamScan(k, ranges, -math.radians(135), step, 30.0, (0.0, 0.0, 0.0))
            w.write(scan_c, ns, store.serialize_cdr(m.laser_scan(ns, body),
                                                    "sensor_msgs/msg/LaserScan"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, default=20_000, help="scans in the bag")
    ap.add_argument("--beams", type=int, default=1081, help="beams per scan")
    ap.add_argument("--runs", type=int, default=5, help="reads, each in a fresh process")
    ap.add_argument("--json", type=Path, help="write the figures here")
    a = ap.parse_args()
    if a.scans < 2 or a.beams < 2 or a.runs < 1:
        raise SystemExit("error: --scans and --beams must be at least 2, --runs at least 1")
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="jisa-bag-bench-") as tmp:
        bag = Path(tmp) / "bag"
        t = time.perf_counter()
        write(bag, a.scans, a.beams)
        size = sum(f.stat().st_size for f in bag.iterdir())
        print(f"bag: {a.scans} scans of {a.beams} beams, odometry at {ODOM_HZ} Hz, "
              f"{size / 2**20:.0f} MiB, written in {time.perf_counter() - t:.1f} s")
        runs = []
        for i in range(a.runs):
            done = subprocess.run([sys.executable, "-c", READ, str(bag)], cwd=root,
                                  capture_output=True, text=True, check=True)
            n, seconds, rss = done.stdout.split()
            runs.append({"scans": int(n), "seconds": float(seconds), "peak_rss_mib": float(rss)})
            print(f"run {i + 1}: {n} scans read in {float(seconds):.2f} s, "
                  f"peak RSS {float(rss):.0f} MiB", flush=True)
    out = {"scans": a.scans, "beams": a.beams, "odom_hz": ODOM_HZ, "bag_mib": size / 2**20,
           "median_seconds": statistics.median(r["seconds"] for r in runs),
           "median_peak_rss_mib": statistics.median(r["peak_rss_mib"] for r in runs),
           "runs": runs}
    print(f"median: {out['median_seconds']:.2f} s, {out['median_peak_rss_mib']:.0f} MiB; "
          f"{a.scans / out['median_seconds']:.0f} scans/s")
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
