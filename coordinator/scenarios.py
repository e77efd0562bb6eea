"""Named scenarios for `jisa launch`: which agents run, with what configuration, for how
long in simulated time, and how fast the session clock runs."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any


@dataclass(frozen=True)
class AgentPlan:
    agent_id: str
    kind: str
    config: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    agents: tuple[AgentPlan, ...]
    sim_seconds: float
    tick_s: float = 0.1
    rate: float = 1.0
    """Simulated seconds per wall second of the launcher's clock (0: as fast as the
    agents go)."""
    lockstep: bool = True
    """Deterministic rounds (see `bus_schema.events.Clock`); off, agents consume inputs
    as they arrive."""

    def with_overrides(self, sim_seconds: float | None = None, rate: float | None = None
                       ) -> Scenario:
        return replace(
            self,
            sim_seconds=self.sim_seconds if sim_seconds is None else sim_seconds,
            rate=self.rate if rate is None else rate,
        )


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
    )


SCENARIOS = {"load": _load}
DEFAULT_SCENARIO = "load"


def get_scenario(name: str) -> Scenario:
    factory = SCENARIOS.get(name)
    if factory is None:
        raise KeyError(f"unknown scenario {name!r} (known: {', '.join(sorted(SCENARIOS))})")
    return factory()
