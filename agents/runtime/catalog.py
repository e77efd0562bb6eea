"""Agent kinds by name: what `jisa agent KIND` runs and what replay rebuilds from a
recorded `agent.hello`. Imports are lazy so that one kind's dependencies do not load
for another."""

from __future__ import annotations

import importlib
from typing import Any

from .reducer import Reducer

AGENT_KINDS: dict[str, str] = {
    "load": "agents.load.reducers:LoadSource",
    "asker": "agents.load.reducers:Asker",
    "echo": "agents.load.reducers:EchoSupervisor",
    "coordinator": "coordinator.jisac:Coordinator",
    "puzzle": "agents.puzzle.jisa_agent:PuzzleAgent",
    "sim-supervisor": "agents.supervisor.sim:SimSupervisor",
    "console": "agents.supervisor.console.reducer:ConsoleSupervisor",
    "world": "agents.sim.world_agent:WorldAgent",
    "log-world": "agents.sim.log_world:LogWorldAgent",
    "robot": "agents.robot.agent:RobotAgent",
    "arhmd": "agents.arhmd.agent:HeadsetAgent",
    "slam-coordinator": "coordinator.slam_coordinator:SlamCoordinator",
    "slam-supervisor": "agents.supervisor.slam_sim:SlamSupervisor",
    "scripted": "agents.supervisor.scripted:ScriptedSupervisor",
}


class UnknownAgentKind(KeyError):
    def __str__(self) -> str:
        return f"unknown agent kind {self.args[0]!r} (known: {', '.join(sorted(AGENT_KINDS))})"


def make_reducer(kind: str) -> Reducer[Any]:
    target = AGENT_KINDS.get(kind)
    if target is None:
        raise UnknownAgentKind(kind)
    module, _, attr = target.partition(":")
    cls = getattr(importlib.import_module(module), attr)
    return cls()  # type: ignore[no-any-return]
