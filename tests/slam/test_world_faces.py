"""`World.faces_in`: the obstacle faces rasterised into a given grid, the one routine
behind `World.truth_grid` and the simulated supervisor's floor plan."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents.grid.geometry import GridGeometry
from agents.sim.scenarios import ARENA_GEOMETRY, LOOP_GEOMETRY, scenario
from agents.supervisor.slam_sim import truth_cells


def test_faces_in_a_covering_grid_is_the_truth_grid_and_a_smaller_grid_cuts_them() -> None:
    world = scenario("arena").world
    grid, g = world.truth_grid(0.05)
    assert grid.sum() > 100 and np.array_equal(world.faces_in(g), grid)
    # a grid over the lower-left quarter only: the same cells there, nothing wraps round
    part = GridGeometry(g.x0, g.y0, g.delta, g.rows // 2, g.cols // 2)
    assert np.array_equal(world.faces_in(part), grid[:part.rows, :part.cols])
    lidar, _ = world.truth_grid(0.05, z=0.3, see_glass=False)
    assert np.array_equal(world.faces_in(g, z=0.3, see_glass=False), lidar)
    assert lidar.sum() < grid.sum()


@pytest.mark.parametrize("world, shared", [("arena", ARENA_GEOMETRY), ("loop", LOOP_GEOMETRY)])
def test_faces_in_the_shared_grid_is_the_supervisors_floor_plan(
        world: str, shared: dict[str, Any]) -> None:
    g = GridGeometry(**shared)
    w = scenario(world).world
    plan = truth_cells({"scenario": world}, g)
    assert plan.shape == (g.rows, g.cols) and plan.any()
    # every corner of every obstacle (in the grid) is a floor-plan cell, and the plan
    # holds no more cells than the faces' length can cross (a line of n cells' length
    # visits at most 2n + 1 cells)
    seg = np.concatenate([ob.edges() for ob in w.obstacles])
    ends = g.to_cells(seg.reshape(-1, 2))
    inside = ((ends[:, 0] >= 0) & (ends[:, 0] < g.cols) & (ends[:, 1] >= 0)
              & (ends[:, 1] < g.rows))
    assert inside.any() and plan[ends[inside, 1], ends[inside, 0]].all()
    length = np.hypot(*(seg[:, 1] - seg[:, 0]).T) / g.delta
    assert plan.sum() <= float(np.sum(2 * length + 1))
