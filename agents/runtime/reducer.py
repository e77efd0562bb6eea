"""The reducer contract every agent implements (DESIGN.md rule 1).

`step(state, event) -> (state, outputs)`: pure with respect to the outside world. It
never reads the wall clock, never draws from a global RNG, never touches Zenoh, files or
Rerun. Time comes from `event.stamp_ns`; randomness from a `numpy.random.Generator`
carried in the state and seeded from (session seed, agent id). A reducer may update its
state in place for speed (large grids) as long as the result depends only on the inputs.

The same reducer runs under the node shell, under replay, and in unit tests fed a plain
list of envelopes.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, TypeVar

from bus_schema import Envelope, Event

S = TypeVar("S")


class Reducer(Protocol[S]):
    """What the shell and replay need from an agent."""

    kind: str
    """The agent kind, e.g. 'puzzle', 'robot', 'coordinator'."""

    wants_clock: bool
    """Whether `clock` events are fed to `step` (timers work either way). A clock-driven
    reducer may also define `wants_ticks(state) -> bool`: once it returns False the
    clock source may skip ahead to the next timer instead of ticking."""

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> S: ...

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        """Zenoh key expressions of the agent's inputs (besides the clock)."""
        ...

    def step(self, state: S, event: Envelope) -> tuple[S, Sequence[Event]]: ...

    def digest(self, state: S) -> str:
        """A stable hex digest of the state, published in heartbeats and compared by
        replay."""
        ...


def agent_seed(session_seed: int, agent_id: str) -> int:
    """Per-agent seed derived from the session seed and the agent id (stable across
    Python versions and processes, unlike `hash()`)."""
    h = hashlib.sha256(f"{session_seed}:{agent_id}".encode()).digest()
    return int.from_bytes(h[:8], "little")
