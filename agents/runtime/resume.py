"""Restarting an agent from the recording (DESIGN.md rule 8): what the new process is
told, what it reads back, and how it knows it has all of it.

A process's state is the fold of its inputs. In a lockstep session that fold does not
even depend on the order in which the inputs arrived: each round feeds the inputs stamped
before its marker in (stamp, source, seq) order. So a new process rebuilds the dead one
exactly by feeding the recorded inputs and round markers through the same shell logic,
in stamp order, publishing nothing it had already published (`OutputPort.replay`).

The clock source (the launcher) restarts an agent once the rest of the session is idle
in the current round. It hands the new process a `ResumePoint`: how many events of the
agent it saw, how many events of every source the agent subscribes to it saw (what the
next round marker will promise), and the current marker. The new process reads the
recording until the recording holds all of that (`History.missing`), rebuilds, and goes
on from there.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bus_schema import Envelope
from bus_schema.events import UNCOUNTED_KINDS, AgentHello, Clock


class ResumeError(RuntimeError):
    """The agent cannot be rebuilt: a bad resume point, a recording that lacks what it
    needs, or a rebuild whose outputs differ from the recorded ones. One line."""


@dataclass(frozen=True)
class ResumePoint:
    recording: Path
    """The session's recording (being written by the recorder)."""
    published: int
    """Events of the agent the launcher saw: seq 0 .. published-1 were published."""
    counts: dict[str, int]
    """Per source, the events other than clocks and hellos on the agent's inputs that
    the launcher saw (what the agent would have received by now)."""
    marker_ns: int
    """Stamp of the current round marker (-1: none yet)."""
    marker_round: int
    attempt: int = 1

    def to_json(self) -> dict[str, Any]:
        return {"recording": str(self.recording), "published": self.published,
                "counts": dict(sorted(self.counts.items())), "marker_ns": self.marker_ns,
                "marker_round": self.marker_round, "attempt": self.attempt}

    @classmethod
    def read(cls, path: Path) -> ResumePoint:
        try:
            data = json.loads(path.read_text())
        except OSError as exc:
            raise ResumeError(f"cannot read the resume point {path}: "
                              f"{exc.strerror or exc}") from None
        except ValueError as exc:
            raise ResumeError(f"the resume point {path} is not JSON: {exc}") from None
        try:
            counts = data["counts"]
            if not isinstance(counts, dict) or not all(
                    isinstance(k, str) and isinstance(v, int) and v >= 0
                    for k, v in counts.items()):
                raise TypeError("counts must map sources to counts >= 0")
            point = cls(Path(str(data["recording"])), int(data["published"]), dict(counts),
                        int(data["marker_ns"]), int(data["marker_round"]),
                        int(data.get("attempt", 1)))
        except (KeyError, TypeError, ValueError) as exc:
            raise ResumeError(f"the resume point {path} is malformed: {exc}") from None
        if point.published < 1:
            raise ResumeError(f"the resume point {path} says the agent published nothing: "
                              "there is nothing to resume (start it afresh)")
        return point


def is_marker(env: Envelope, clock_source: str) -> bool:
    return isinstance(env.body, Clock) and env.source == clock_source


def shortfall(expect: Mapping[str, int], got: Mapping[str, int]) -> dict[str, int]:
    """Per source, how many of the events `expect` promises `got` still lacks (the
    sources that lack none left out)."""
    return {src: n - got.get(src, 0) for src, n in expect.items() if got.get(src, 0) < n}


@dataclass
class History:
    """What the recording holds for one agent: its own events by sequence number, and the
    events it subscribes to (other sources'), the clock source's markers among them."""

    agent_id: str
    clock_source: str
    own: dict[int, Envelope] = field(default_factory=dict)
    inputs: list[Envelope] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)
    """Per source, messages on the agent's inputs the recorder quarantined: the agent
    received and counted them too, but they are not events to feed."""

    def missing(self, point: ResumePoint) -> str | None:
        """What the recording still lacks for `point`, in one phrase; None when complete."""
        gaps = [s for s in range(point.published) if s not in self.own]
        if gaps:
            return (f"{len(gaps)} of its own {point.published} events (first seq {gaps[0]})")
        short = shortfall(point.counts, self.counts())
        if short:
            return "events of " + ", ".join(f"{src} ({n} more)" for src, n in sorted(
                short.items()))
        marker = point.marker_ns < 0 or any(
            is_marker(env, self.clock_source) and env.stamp_ns == point.marker_ns
            and isinstance(env.body, Clock) and env.body.round == point.marker_round
            for env in self.inputs)
        if not marker:
            return f"the round marker at {point.marker_ns} ns (round {point.marker_round})"
        return None

    def counts(self) -> dict[str, int]:
        """Per source, the events other than clocks and hellos the agent has received:
        what a round marker's expectation is compared with. It may be more than the
        resume point says (what landed in the recording after the launcher looked)."""
        got: dict[str, int] = dict(self.rejected)
        for env in self.inputs:
            if env.kind not in UNCOUNTED_KINDS:
                got[env.source] = got.get(env.source, 0) + 1
        return got

    def in_feed_order(self) -> list[Envelope]:
        """The inputs in stamp order, a marker before the events stamped with it (those
        were produced in its round and are fed at the next).

        Other agents' hellos are the exception to "every input arrives": one published
        before this agent subscribed never reached it, so no marker counts them. Only
        those its recorded outputs name as causes are fed (a hello is said at start-up,
        long before the outputs that follow it)."""
        consumed = {c for env in self.own.values() for c in env.causes}
        return sorted((e for e in self.inputs
                       if not isinstance(e.body, AgentHello) or e.id in consumed),
                      key=lambda e: (e.stamp_ns, 0 if is_marker(e, self.clock_source) else 1,
                                     e.source, e.seq))
