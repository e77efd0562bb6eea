"""`jisa inspect --out` for SLAM sessions: the robot, headset and global maps at the
chosen time as PNG (north up; unknown grey, free white, occupied black), and the last
robot pose estimate."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from agents.grid.render import occupancy_image
from bus_schema import Envelope
from bus_schema.slam import SlamMapDelta, SlamPose

from .inspect import FOLDS
from .puzzle_fold import _save_png


def fold_maps(events: Iterable[Envelope], out: Path) -> dict[str, Any]:
    grids: dict[str, np.ndarray[Any, Any]] = {}
    geoms: dict[str, tuple[float, float, float, int, int]] = {}
    pose: SlamPose | None = None
    for e in events:
        b = e.body
        if isinstance(b, SlamMapDelta):
            geom = (b.x0, b.y0, b.delta, b.rows, b.cols)
            if geoms.get(b.layer) != geom:  # a recording may start after the keyframe
                grids[b.layer] = np.full((b.rows, b.cols), -1, np.int8)
                geoms[b.layer] = geom
            grids[b.layer] = b.fold(grids[b.layer])
        elif isinstance(b, SlamPose):
            pose = b
    report: dict[str, Any] = {}
    for layer, grid in sorted(grids.items()):
        _save_png(out / f"map-{layer}.png", np.ascontiguousarray(occupancy_image(grid)[::-1]))
        x0, y0, delta, rows, cols = geoms[layer]
        report[layer] = {"rows": rows, "cols": cols, "delta": delta, "x0": x0, "y0": y0,
                         "occupied": int((grid >= 50).sum()), "free": int((grid == 0).sum())}
    if pose is not None:
        report["robot_pose"] = list(pose.pose)
        report["n_eff"] = pose.n_eff
    return report


FOLDS["maps"] = fold_maps
