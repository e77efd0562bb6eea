"""Agents of the load scenarios, which exercise the backbone before the applications
exist: a traffic source driven by the clock, an asker that sends `help.request`s on a
fixed simulated-time period, and an echo supervisor that answers them."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from bus_schema import Envelope, Event, key_expr
from bus_schema.events import Clock, HelpRequest, HelpResponse, LoadSample


@dataclass
class SourceState:
    burst: int
    size: int
    emitted: int = 0


class LoadSource:
    """On every clock tick, emit `burst` samples of `size` bytes."""

    kind = "load"
    wants_clock = True

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> SourceState:
        return SourceState(burst=int(config.get("burst", 10)), size=int(config.get("size", 100)))

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return ()

    def step(self, state: SourceState, event: Envelope) -> tuple[SourceState, Sequence[Event]]:
        if not isinstance(event.body, Clock):
            return state, ()
        out = []
        for _ in range(state.burst):
            payload = (state.emitted.to_bytes(8, "little") * (state.size // 8 + 1))[: state.size]
            out.append(LoadSample(state.emitted, payload))
            state.emitted += 1
        return state, out

    def digest(self, state: SourceState) -> str:
        return hashlib.sha256(f"{state.emitted}".encode()).hexdigest()[:16]


@dataclass
class AskerState:
    period_ns: int
    next_ask_ns: int = 0
    asked: int = 0
    answered: int = 0


class Asker:
    """Sends a `help.request` every `period_s` of simulated time and counts answers."""

    kind = "asker"
    wants_clock = True

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> AskerState:
        return AskerState(period_ns=int(float(config.get("period_s", 0.5)) * 1e9))

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return (key_expr(session, "*", HelpResponse.STREAM),)

    def step(self, state: AskerState, event: Envelope) -> tuple[AskerState, Sequence[Event]]:
        body = event.body
        if isinstance(body, HelpResponse):
            state.answered += 1
            return state, ()
        if isinstance(body, Clock) and event.stamp_ns >= state.next_ask_ns:
            state.next_ask_ns = event.stamp_ns + state.period_ns
            state.asked += 1
            return state, (
                HelpRequest(
                    request_id=f"ask-{state.asked}", requester="asker", task="load_probe",
                    sc_metric="none", sc_value=0.0, sc_threshold=1.0,
                    no_response_strategy="hold_and_continue", timeout_ns=0, blocking=False,
                ),
            )
        return state, ()

    def digest(self, state: AskerState) -> str:
        return hashlib.sha256(f"{state.asked}:{state.answered}".encode()).hexdigest()[:16]


@dataclass
class EchoState:
    answered: int = 0


class EchoSupervisor:
    """Approves every `help.request` at once: the round-trip partner of the bench."""

    kind = "echo"
    wants_clock = False

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> EchoState:
        return EchoState()

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return (key_expr(session, "*", HelpRequest.STREAM),)

    def step(self, state: EchoState, event: Envelope) -> tuple[EchoState, Sequence[Event]]:
        if not isinstance(event.body, HelpRequest):
            return state, ()
        state.answered += 1
        return state, (HelpResponse(event.body.request_id, "approve", responder="echo"),)

    def digest(self, state: EchoState) -> str:
        return hashlib.sha256(f"{state.answered}".encode()).hexdigest()[:16]
