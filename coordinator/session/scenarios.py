"""Named scenarios for `jisa launch` (`SCENARIOS`): the backbone load, the puzzle and
SLAM sessions of `puzzle_scenarios` and `slam_scenarios`, and the full session that
runs both with one supervisor."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from agents.puzzle.runs import MODES
from coordinator.session.plan import AgentPlan, Scenario
from coordinator.session.puzzle_scenarios import (
    ASKING,
    DEFAULT_PUZZLES,
    PUZZLE_SCENARIO_MODES,
    SUPERVISING,
    puzzle_events,
    puzzle_scenario,
    puzzle_specs,
)
from coordinator.session.slam_scenarios import DRIVEN_WORLDS, slam_scenario
from recorder.load_summary import load_summary
from recorder.puzzle_summary import puzzle_summary
from recorder.slam_summary import slam_summary


def _load() -> Scenario:
    return Scenario(
        name="load",
        description="backbone load: two traffic sources, an asker and an echo supervisor",
        agents=(
            AgentPlan("load1", "load", {"burst": 20, "size": 256}),
            AgentPlan("load2", "load", {"burst": 20, "size": 256}),
            AgentPlan("asker", "asker", {"period_s": 0.5}),
            AgentPlan("supervisor", "echo"),
        ),
        sim_seconds=10.0,
        tick_s=0.05,
        rate=2.0,
        summarize={"load": load_summary},
    )


def _puzzle(mode: str) -> Callable[[], Scenario]:
    def make() -> Scenario:
        return puzzle_scenario(mode)

    return make


def _slam(mode: str, world: str = "arena") -> Callable[[], Scenario]:
    def make() -> Scenario:
        return slam_scenario(mode, world=world)

    return make


def _full() -> Scenario:
    from coordinator.session.scenarios import full_scenario

    return full_scenario()


def full_scenario(seed_specs: Any = None) -> Scenario:
    """The whole JISA session: the arena with the robot and the headset plus the puzzle
    agents, all served by one simulated supervisor through one coordinator (its queue
    decides whom the supervisor answers first), recorded to one file."""
    specs = seed_specs or DEFAULT_PUZZLES
    slam = slam_scenario("jisa")
    agents = list(slam.agents)
    agents[1:1] = [AgentPlan(s.agent_id, "puzzle", {"mode": "jisa", **ASKING}) for s in specs]
    agents = [replace(a, config={**a.config, **SUPERVISING}) if a.agent_id == "supervisor"
              else a for a in agents]

    return Scenario(
        name="full", description="the arena (robot, AR-HMD) and "
        f"{len(specs)} puzzle agents, one simulated supervisor, one coordinator",
        agents=tuple(agents), sim_seconds=3600.0, tick_s=0.1, rate=0.0,
        initial_events=lambda seed: puzzle_events(specs, seed),
        done_when=(*slam.done_when, *((s.agent_id, "puzzle.solved") for s in specs)),
        summarize={"slam": slam_summary, "puzzle": puzzle_summary})


def scenario_with_puzzles(name: str, images: Sequence[str] | None = None,
                          agents: int | None = None, mode: str | None = None) -> Scenario:
    """Scenario `name` (one of `PUZZLE_SCENARIO_MODES`) with its puzzle agents as asked:
    `puzzle_specs(images, agents)`, run in `mode` (default the scenario's). The full
    scenario's puzzles run in jisa mode only (they share its supervisor with the SLAM
    agents)."""
    if name not in PUZZLE_SCENARIO_MODES:
        raise ValueError(f"scenario {name!r} has no puzzle agents: --image, --agents and "
                         f"--mode apply to {', '.join(PUZZLE_SCENARIO_MODES)}")
    if mode is not None and mode not in MODES:
        raise ValueError(f"--mode must be one of {', '.join(MODES)}, not {mode!r}")
    if name == "full" and mode not in (None, "jisa"):
        raise ValueError("the full scenario runs its puzzles in jisa mode; for "
                         f"{mode} use --scenario puzzle --mode {mode}")
    specs = puzzle_specs(images, agents)
    if name == "full":
        return full_scenario(specs)
    return puzzle_scenario(mode or PUZZLE_SCENARIO_MODES[name], specs)


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "load": _load,
    "puzzle": _puzzle("jisa"),
    "puzzle-sc": _puzzle("sc"),
    "puzzle-autonomous": _puzzle("autonomous"),
    "slam": _slam("jisa"),
    "slam-autonomous": _slam("autonomous"),
    # Every world driven along its path: slam-loop, slam-corridors, slam-corridors-cw,
    # slam-offices, each also -autonomous.
    **{f"slam-{world}{suffix}": _slam(mode, world) for world in DRIVEN_WORLDS
       for mode, suffix in (("jisa", ""), ("autonomous", "-autonomous"))},
    "full": _full,
}
DEFAULT_SCENARIO = "full"


def get_scenario(name: str) -> Scenario:
    from coordinator.session.slam_log_scenarios import LOG_SCENARIOS

    if name in LOG_SCENARIOS:
        raise KeyError(f"scenario {name!r} plays a recorded log: give --log PATH")
    factory = SCENARIOS.get(name)
    if factory is None:
        known = sorted([*SCENARIOS, *LOG_SCENARIOS])
        raise KeyError(f"unknown scenario {name!r} (known: {', '.join(known)})")
    return factory()
