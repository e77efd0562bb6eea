"""What every projector shares: the fold state (`ViewState`), which layout it holds
(puzzles, SLAM, both), and the registry of projectors by event kind (`projects`
registers one, `chain` adds a second after it)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from bus_schema import Envelope
from bus_schema.events import HelpRequest

PUZZLE_KINDS = frozenset({"puzzle"})
"""Agent kinds that make a puzzle layout."""
SLAM_KINDS = frozenset({"robot", "arhmd", "world"})
"""Agent kinds that make a SLAM layout."""


@dataclass
class ViewState:
    """What the projection remembers between events (the fold)."""

    pieces: dict[str, np.ndarray[Any, Any]] = field(default_factory=dict)
    requests: dict[str, HelpRequest] = field(default_factory=dict)
    puzzles: list[str] = field(default_factory=list)
    agents: dict[str, str] = field(default_factory=dict)
    """Agent id -> kind (from `agent.hello`, or `session.start`'s `agent_kinds`)."""
    slam: bool = False
    """A SLAM event has been seen (a recording may lack the SLAM agents' hellos)."""

    def has_puzzles(self) -> bool:
        return bool(self.puzzles) or not PUZZLE_KINDS.isdisjoint(self.agents.values())

    def has_slam(self) -> bool:
        return self.slam or not SLAM_KINDS.isdisjoint(self.agents.values())

    def layout(self) -> str:
        """`puzzle`, `slam`, `full` (both) or `log` (neither: the text log only)."""
        puzzles, slam = self.has_puzzles(), self.has_slam()
        return "full" if puzzles and slam else "puzzle" if puzzles else "slam" if slam \
            else "log"

    def application_id(self) -> str:
        """One application id per layout (`jisa-puzzle`, `jisa-slam`, `jisa-full`,
        `jisa-log`): the viewer remembers one blueprint per application id."""
        return f"jisa-{self.layout()}"


Projector = Callable[[rr.RecordingStream, ViewState, Envelope], None]
PROJECTORS: dict[type, Projector] = {}


def projects(*kinds: type) -> Callable[[Projector], Projector]:
    def wrap(fn: Projector) -> Projector:
        for k in kinds:
            PROJECTORS[k] = fn
        return fn

    return wrap


def log_text(rec: rr.RecordingStream, text: str, level: str = "INFO") -> None:
    rec.log("log", rr.TextLog(text, level=level))


def chain(kind: type, extra: Projector) -> None:
    """Add `extra` after the projector already registered for `kind`."""
    first = PROJECTORS.get(kind)

    def both(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
        if first is not None:
            first(rec, st, e)
        extra(rec, st, e)

    PROJECTORS[kind] = both


def jpeg(img: np.ndarray[Any, Any]) -> Any:
    """Photographs go in as JPEG: a session logs hundreds of cluster images."""
    return rr.Image(img).compress(jpeg_quality=85)
