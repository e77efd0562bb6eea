"""A whole lockstep session in one process: the same reducers in the same node shells,
the same clock rules (`lockstep.next_tick`), the same round semantics, with an
in-memory bus in place of Zenoh. A multi-process session and an in-process run of the
same scenario and seed produce the same events (the tests compare them); the in-process
form is what benchmarks use to run many sessions quickly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import zenoh

from agents.runtime.catalog import make_reducer
from agents.runtime.ports import OutputPort
from agents.runtime.reducer import agent_seed
from agents.runtime.shell import NodeShell, ShellConfig
from bus_schema import Envelope
from bus_schema.events import Clock, SessionEnd, SessionStart
from coordinator.session.lockstep import next_tick
from coordinator.session.plan import Scenario

LAUNCHER_ID = "launcher"


@dataclass
class InProcessResult:
    events: list[Envelope]
    sim_ns: int
    reason: str
    shells: dict[str, NodeShell] = field(default_factory=dict)


class InProcessSession:
    def __init__(self, scenario: Scenario, seed: int, session: str = "inproc") -> None:
        self.scenario = scenario
        self.seed = seed
        self.session = session
        self.events: list[Envelope] = []
        self.seen: set[tuple[str, str]] = set()
        self.shells: dict[str, NodeShell] = {}
        self._subs: list[tuple[str, list[zenoh.KeyExpr]]] = []
        self._match: dict[str, list[str]] = {}
        self.launcher = OutputPort(None, session, LAUNCHER_ID, on_emit=self._deliver)

    def _deliver(self, env: Envelope, data: bytes) -> None:
        self.events.append(env)
        self.seen.add((env.source, env.kind))
        key = env.key
        targets = self._match.get(key)
        if targets is None:
            k = zenoh.KeyExpr(key)
            targets = [a for a, keys in self._subs if any(s.intersects(k) for s in keys)]
            self._match[key] = targets
        for agent in targets:
            if agent != env.source:
                self.shells[agent].handle(key, data)

    def run(self) -> InProcessResult:
        """Run to the scenario's end: its simulated duration, or `done_when`."""
        sc = self.scenario
        for plan in sc.agents:
            shell = NodeShell(make_reducer(plan.kind), ShellConfig(
                session=self.session, agent_id=plan.agent_id,
                seed=agent_seed(self.seed, plan.agent_id), config=plan.config, lockstep=True))
            self.shells[plan.agent_id] = shell
            self._subs.append((plan.agent_id, [zenoh.KeyExpr(k) for k in shell.input_keys()]))
        for plan in sc.agents:
            shell = self.shells[plan.agent_id]
            shell.start(OutputPort(None, self.session, plan.agent_id, on_emit=self._deliver),
                        OutputPort(None, self.session, plan.agent_id))
        self.launcher.emit(SessionStart(
            scenario=sc.name, seed=self.seed, agents=tuple(a.agent_id for a in sc.agents),
            config=sc.start_config()), 0)
        for body in sc.initial_events(self.seed):
            self.launcher.emit(body, 0)
        reason, sim_ns = self._drive()
        self.launcher.emit(SessionEnd(reason=reason, ok=True), sim_ns)
        for shell in self.shells.values():
            shell.finish()
        return InProcessResult(self.events, sim_ns, reason, self.shells)

    def _next_due(self) -> int | None:
        dues = [d for s in self.shells.values() if (d := s.timers.next_due()) is not None]
        return min(dues) if dues else None

    def _drive(self) -> tuple[str, int]:
        sc = self.scenario
        tick_ns, end_ns = int(sc.tick_s * 1e9), int(sc.sim_seconds * 1e9)
        sim_ns = last_marker = 0
        while sim_ns < end_ns:
            every_tick = any(s.wants_ticks() for s in self.shells.values())
            sim_ns = next_tick(sim_ns, last_marker, tick_ns, end_ns, 0.0, every_tick,
                               self._next_due())
            rnd = 0
            while True:
                before = len(self.events)
                last_marker = sim_ns + rnd
                self.launcher.emit(Clock(rate=0.0, round=rnd), last_marker)
                if len(self.events) == before + 1:
                    break
                rnd += 1
            if sc.is_done(self.seen):
                return "done", sim_ns
        return "completed", sim_ns


def run_in_process(scenario: Scenario, seed: int, session: str = "inproc") -> InProcessResult:
    return InProcessSession(scenario, seed, session).run()


__all__ = ["InProcessResult", "InProcessSession", "run_in_process"]
