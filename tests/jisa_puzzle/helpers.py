from __future__ import annotations

from typing import Any

from agents.puzzle.jisa_agent import PuzzleAgent, PuzzleAgentState
from bus_schema import Envelope, Event
from bus_schema.puzzle import PuzzleTask
from coordinator.session.puzzle_scenarios import PuzzleSpec, puzzle_events

SMALL = (PuzzleSpec("puzzle1", "skimage:chelsea", 28, 224, 168),
         PuzzleSpec("puzzle2", "skimage:coffee", 28, 224, 168))


class AgentFeed:
    """A puzzle agent fed by hand, as the coordinator would."""

    def __init__(self, mode: str = "jisa", **config: Any) -> None:
        # Threshold above the entropy maximum: every merge asks, so tests can steer each.
        config.setdefault("sc_threshold", 9.0)
        config.setdefault("sure_score", 0.0)  # and no merge is sure enough to skip asking
        self.agent = PuzzleAgent()
        self.state: PuzzleAgentState = self.agent.init("puzzle1", {"mode": mode, **config}, 0)
        self.seq = 0
        self.t = 0

    def send(self, body: Event, source: str = "coordinator") -> list[Event]:
        self.seq += 1
        self.t += 1000
        self.state, out = self.agent.step(self.state, Envelope("s", source, self.seq, self.t,
                                                               body))
        return list(out)

    def task(self) -> list[Event]:
        task = next(e for e in puzzle_events(SMALL[:1], 0) if isinstance(e, PuzzleTask))
        return self.send(task, source="launcher")
