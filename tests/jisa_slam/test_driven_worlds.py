"""JISA SLAM sessions on every world driven along its path (`DRIVEN_WORLDS`): the
session's agents get the world's own grid, and a short session runs and is summed up
against that world."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from agents.sim.scenarios import WORLD_GEOMETRY
from coordinator.cli.app import app
from coordinator.session.inprocess import run_in_process
from coordinator.session.scenarios import get_scenario
from coordinator.session.slam_scenarios import DRIVEN_WORLDS, slam_scenario


@pytest.mark.parametrize("world", DRIVEN_WORLDS)
def test_every_driven_world_gives_its_agents_its_own_grid(world: str) -> None:
    sc = slam_scenario("jisa", world=world)
    plans = {p.agent_id: dict(p.config) for p in sc.agents}
    assert plans["world"]["scenario"] == world and plans["world"]["teleop"]
    for agent in ("robot", "coordinator", "supervisor"):
        assert plans[agent]["geometry"] == WORLD_GEOMETRY[world]
    assert "arhmd" not in plans
    assert sc.name == f"slam-{world}"


def test_a_short_session_on_the_office_floor_runs_and_is_judged_on_it() -> None:
    sc = slam_scenario("jisa", particles=5, world="offices", sim_seconds=25.0)
    result = run_in_process(sc, 1, session="offices")
    s = sc.summarize["slam"](result.events)
    assert s["scans"] > 20
    assert s["errors"] == 0
    # Judged against the office floor's plan: 25 s map a tenth of the floor, on it.
    assert 0.05 < s["robot_map_f1"] < 0.5
    # Over the area it covers, the same map is judged by the walls it could have found.
    assert s["robot_map_f1_mapped"] > 0.8
    assert s["ate_rmse_m"] is not None and s["ate_rmse_m"] < 0.1
    # The world-frame error is one rigid placement of the path; the ATE is the best one.
    assert s["ate_rmse_m"] <= s["anchored_rmse_m"] < 0.3


def test_an_unknown_world_is_refused_in_one_line() -> None:
    with pytest.raises(ValueError, match="world must be arena or one of loop, corridors"):
        slam_scenario("jisa", world="moon")


@pytest.mark.parametrize("world", DRIVEN_WORLDS)
def test_every_driven_world_is_a_launch_scenario_both_ways(world: str) -> None:
    for name, mode in ((f"slam-{world}", "jisa"), (f"slam-{world}-autonomous", "autonomous")):
        sc = get_scenario(name)
        plans = {p.agent_id: dict(p.config) for p in sc.agents}
        assert sc.name == name
        assert plans["world"]["scenario"] == world and plans["robot"]["mode"] == mode
        assert ("supervisor" in plans) == (mode == "jisa")
    listed = CliRunner().invoke(app, ["launch", "--list"]).output
    assert f"slam-{world} " in listed and f"slam-{world}-autonomous " in listed
