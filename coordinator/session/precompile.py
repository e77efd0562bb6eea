"""Compile the SLAM kernels into numba's on-disk cache, ahead of the first run.

The scan matcher's and the map update's kernels (``match_kernel``, ``ray_kernel``)
are compiled on first use and cached next to their sources; compiling them takes
10-25 s, which a fresh checkout would otherwise spend inside its first SLAM run or
session. ``make setup`` runs this once::

    python -m coordinator.session.precompile

It runs the filter briefly on the simulated arena, with the default free-cell test
and with the symmetric one (the two kinds of map the kernels read), so every
signature a run uses is compiled.
"""

from __future__ import annotations

import time

from agents.robot.config import SlamConfig
from agents.robot.rbpf import RBPF
from agents.sim.scenarios import arena, simulate


def main() -> None:
    start = time.perf_counter()
    run = simulate(arena(), "C", 0, max_scans=40)
    for cfg in (SlamConfig(particles=2),
                SlamConfig(particles=2, symmetric_free_test=True, refine_symmetric=True)):
        x, y, th = (float(v) for v in run.ground_truth[0])
        slam = RBPF(cfg, seed=0, initial_pose=(x, y, th))
        for scan in run.scans:
            slam.step(scan)
    print(f"SLAM kernels compiled and cached in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
