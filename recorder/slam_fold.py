"""`jisa inspect --out` for SLAM sessions: the robot, headset and global maps at the
chosen time as PNG (north up; unknown grey, free white, occupied black) and as nav2
map_server's pair (`map-LAYER.pgm` + `map-LAYER.yaml`, `agents.grid.nav2`), and the last
robot pose estimate."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.grid.geometry import GridGeometry
from agents.grid.nav2 import write_map
from agents.grid.render import occupancy_image
from bus_schema import Envelope
from bus_schema.slam import OccupancyGrid, SlamMapDelta, SlamPose

from .inspect import FOLDS
from .puzzle_fold import _save_png


@dataclass
class MapLayer:
    """One layer's grid folded from its deltas, with where it lies: cell (0, 0) is the
    square of side `delta` m whose south-west corner is (`x0`, `y0`)."""

    grid: OccupancyGrid
    x0: float
    y0: float
    delta: float

    @property
    def grid_geometry(self) -> GridGeometry:
        rows, cols = self.grid.shape
        return GridGeometry(self.x0, self.y0, self.delta, rows, cols)

    @property
    def geometry(self) -> tuple[float, float, float, int, int]:
        """(x0, y0, delta, rows, cols), as a `SlamMapDelta` gives its grid's."""
        g = self.grid_geometry
        return g.x0, g.y0, g.delta, g.rows, g.cols


def map_layers(events: Iterable[Envelope]) -> tuple[dict[str, MapLayer], SlamPose | None]:
    """Every map layer of the events folded to its last delta, and the last pose estimate."""
    layers: dict[str, MapLayer] = {}
    pose: SlamPose | None = None
    for e in events:
        b = e.body
        if isinstance(b, SlamMapDelta):
            layer = layers.get(b.layer)
            grid = b.fold_layer((layer.grid, layer.geometry) if layer else None)
            layers[b.layer] = MapLayer(grid, b.x0, b.y0, b.delta)
        elif isinstance(b, SlamPose):
            pose = b
    return layers, pose


def fold_maps(events: Iterable[Envelope], out: Path) -> dict[str, Any]:
    layers, pose = map_layers(events)
    report: dict[str, Any] = {}
    for name, layer in sorted(layers.items()):
        grid = layer.grid
        _save_png(out / f"map-{name}.png", np.ascontiguousarray(occupancy_image(grid)[::-1]))
        yml, _ = write_map(out, grid, layer.grid_geometry, name=f"map-{name}")
        rows, cols = grid.shape
        report[name] = {"rows": rows, "cols": cols, "delta": layer.delta, "x0": layer.x0,
                        "y0": layer.y0, "occupied": int((grid >= 50).sum()),
                        "free": int((grid == 0).sum()), "nav2": yml.name}
    if pose is not None:
        report["robot_pose"] = list(pose.pose)
        report["n_eff"] = pose.n_eff
    return report


FOLDS["maps"] = fold_maps
