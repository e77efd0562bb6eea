"""Path planning on the global occupancy grid (the robot's navigation SC).

The grid is inflated by the robot's radius: a cell is blocked when an occupied cell is
closer than `radius`. Free space is closed by `close_cells` cells first (a LiDAR's
free rays leave unknown holes between beams far away); unknown cells are not
traversable, so a goal in unmapped space, or one behind a gap narrower than the
robot, has no valid path. The search is a minimum-cost path over the 8-connected grid
(`skimage.graph.MCP_Geometric`, Dijkstra in C, the same optimum A* finds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from skimage.graph import MCP_Geometric

from agents.grid.geometry import GridGeometry

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PlannerConfig:
    radius: float = 0.25
    close_cells: int = 2
    waypoint_spacing: float = 0.5
    start_clearance: float = 0.2


def traversable(grid: NDArray[np.int8], geometry: GridGeometry, cfg: PlannerConfig
                ) -> NDArray[np.bool_]:
    occupied = grid == 100
    free = grid == 0
    if cfg.close_cells > 0:
        free = ndimage.binary_dilation(free, iterations=cfg.close_cells)
    clearance = ndimage.distance_transform_edt(~occupied) * geometry.delta
    return np.asarray(free & (clearance >= cfg.radius))


def plan(grid: NDArray[np.int8], geometry: GridGeometry, start_xy: FloatArray,
         goal_xy: FloatArray, cfg: PlannerConfig | None = None) -> FloatArray | None:
    """Waypoints (K, 2) from near the start to the goal, or None when there is no path."""
    cfg = cfg or PlannerConfig()
    ok = traversable(grid, geometry, cfg)
    cells = geometry.to_cells(np.stack([np.asarray(start_xy, float)[:2],
                                        np.asarray(goal_xy, float)[:2]]))
    (sc, sr), (gc, gr) = cells.tolist()
    rows, cols = ok.shape
    if not (0 <= sr < rows and 0 <= sc < cols and 0 <= gr < rows and 0 <= gc < cols):
        return None
    # The robot may stand closer to a wall than its radius: free its own surroundings.
    k = max(round(cfg.start_clearance / geometry.delta), 1)
    r0, r1, c0, c1 = max(sr - k, 0), min(sr + k + 1, rows), max(sc - k, 0), min(sc + k + 1, cols)
    ok[r0:r1, c0:c1] |= grid[r0:r1, c0:c1] != 100
    if not ok[gr, gc]:
        return None
    cost = np.where(ok, 1.0, np.inf)
    mcp = MCP_Geometric(cost, fully_connected=True)
    costs, _ = mcp.find_costs([(sr, sc)], [(gr, gc)])
    if not np.isfinite(costs[gr, gc]):
        return None
    path = np.asarray(mcp.traceback((gr, gc)), dtype=np.float64)  # (K, 2) row, col
    step = max(round(cfg.waypoint_spacing / geometry.delta), 1)
    pick = np.unique(np.r_[np.arange(step, len(path), step), len(path) - 1])
    xy = np.stack([geometry.x0 + (path[pick, 1] + 0.5) * geometry.delta,
                   geometry.y0 + (path[pick, 0] + 0.5) * geometry.delta], axis=1)
    xy[-1] = np.asarray(goal_xy, float)[:2]
    return np.asarray(xy)
