"""What a session is made of: the agents it runs (`AgentPlan`) and the `Scenario` that
says how it is driven, ended and summarised. A leaf module: the scenario files, the
launcher and the in-process runner all import it, and it imports none of them."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from bus_schema import Envelope, Event


@dataclass(frozen=True)
class AgentPlan:
    agent_id: str
    kind: str
    config: dict[str, Any] = field(default_factory=dict)


def _no_events(seed: int) -> Sequence[Event]:
    return ()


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
    initial_events: Callable[[int], Sequence[Event]] = _no_events
    """Events the clock source publishes right after `session.start` (given the seed)."""
    done_when: tuple[tuple[str, str], ...] = ()
    """(agent, kind) pairs: the session ends early once each agent has published one."""
    summarize: Mapping[str, Callable[[list[Envelope]], dict[str, Any]]] = field(
        default_factory=dict)
    """One fold of the recorded events per application of the scenario, keyed by the
    application's name (`puzzle`, `slam`, `load`): each gives that application's block
    of `summary.json` (`coordinator.session.summary`)."""
    restart_budget: int = 3
    """Restarts per agent per session when its process dies (lockstep sessions: the new
    process rebuilds from the recording); past it, or at 0, a death ends the session."""

    def with_overrides(self, sim_seconds: float | None = None, rate: float | None = None
                       ) -> Scenario:
        return replace(
            self,
            sim_seconds=self.sim_seconds if sim_seconds is None else sim_seconds,
            rate=self.rate if rate is None else rate,
        )

    def start_config(self) -> dict[str, Any]:
        """The `session.start` config: the clock, and every agent's kind (the coordinator
        routes by kind and must not depend on having caught every `agent.hello`)."""
        return {"sim_seconds": self.sim_seconds, "tick_s": self.tick_s, "rate": self.rate,
                "agent_kinds": {a.agent_id: a.kind for a in self.agents}}

    def is_done(self, seen: set[tuple[str, str]]) -> bool:
        return bool(self.done_when) and all(p in seen for p in self.done_when)
