"""The event kinds every agent shares (lifecycle, errors, gaps, clock and timers, and the
JISA interaction events). Application kinds live in their own modules of this package.

Naming follows the paper: a `help.request` is an SC-based request for assistance with a
self-confidence metric, its value and threshold, and a no-response strategy; an
`intervention` is SA-based and may come at any time.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from .envelope import key_expr
from .interventions import InterventionBody
from .registry import Event, event_kind
from .types import Array, ArraySpec, JSONField

PAYLOAD_ARRAY = ArraySpec(max_elements=1 << 25)
Decision = Literal["approve", "decline", "edit"]
NoResponseStrategy = Literal["wait", "rerequest", "timeout_default", "hold_and_continue"]
"""The paper's no-response strategies: wait for the answer; request again after each
time-out; after the time-out take a default decision; put the request on hold and let
the agent continue with other work (it is answered whenever the supervisor gets to it)."""


def _empty_arrays() -> dict[str, Any]:
    return {}


# ------------------------------------------------------------------ lifecycle


@event_kind("agent.hello")
@dataclass(frozen=True)
class AgentHello(Event):
    """First output of every agent: everything replay needs to rebuild its reducer."""

    agent_id: str
    agent_kind: str
    config: JSONField
    seed: int
    code_version: str
    inputs: tuple[str, ...] = ()
    wants_clock: bool = False
    lockstep: bool = False


@event_kind("agent.heartbeat")
@dataclass(frozen=True)
class AgentHeartbeat(Event):
    state_digest: str
    inputs_consumed: int
    outputs_published: int
    rejected: int = 0


@event_kind("agent.bye")
@dataclass(frozen=True)
class AgentBye(Event):
    """Last output of an agent that stops cleanly; its causes close the input log."""

    reason: str
    state_digest: str
    inputs_consumed: int
    outputs_published: int
    rejected: int = 0
    cpu_s: float = 0.0
    """CPU seconds the agent's process used (replay compares its own speed to this)."""


@event_kind("agent.lost")
@dataclass(frozen=True)
class AgentLost(Event):
    """Written by the recorder when an agent's liveliness ends without `agent.bye`
    (after a grace of 1 s for a bye still on its way, `recorder.node.LOST_GRACE_S`)."""

    agent_id: str
    last_seq: int


@event_kind("agent.restarted")
@dataclass(frozen=True)
class AgentRestarted(Event):
    """Written by the clock source (the launcher) when it restarts an agent that died:
    the new process rebuilds its state from the recording and goes on from output
    `published` (its outputs before that are the dead process's). No agent subscribes
    to it, so a restarted session's agents see exactly the inputs of an uninterrupted
    one."""

    agent_id: str
    attempt: int
    """1 for the agent's first restart in the session."""
    budget: int
    """Restarts allowed per agent in the session."""
    reason: str
    """How the process died, in one line."""
    published: int
    """Events of the agent the clock source had seen: the new process's first is this."""


@event_kind("session.start")
@dataclass(frozen=True)
class SessionStart(Event):
    scenario: str
    seed: int
    agents: tuple[str, ...]
    config: JSONField


@event_kind("session.end")
@dataclass(frozen=True)
class SessionEnd(Event):
    reason: str
    ok: bool


# ------------------------------------------------------------------ faults


@event_kind("error")
@dataclass(frozen=True)
class Error(Event):
    """A rejected input. `stage` says who rejected it: the shell's decoder, the agent's
    reducer (a well-formed event that makes no sense now), or the coordinator's router."""

    stage: Literal["decode", "reducer", "route"]
    error_type: str
    reason: str
    rejected_key: str = ""
    rejected_id: tuple[str, int] | None = None


def rejection(env: Any, reason: str, stage: Literal["decode", "reducer", "route"] = "reducer",
              error_type: str = "Rejected") -> Error:
    """The `error` event that rejects input `env` (an `Envelope`) for `reason`."""
    return Error(stage=stage, error_type=error_type, reason=reason, rejected_key=env.key,
                 rejected_id=env.id)


@event_kind("gap")
@dataclass(frozen=True)
class Gap(Event):
    """Written by the recorder: events `first_missing..last_missing` of a source never
    arrived."""

    gap_source: str
    first_missing: int
    last_missing: int


# ------------------------------------------------------------------ time


@event_kind("clock")
@dataclass(frozen=True)
class Clock(Event):
    """The session's one clock source: simulation time is the envelope's `stamp_ns`.

    In lockstep sessions each tick has rounds: at round r every agent processes, in
    (stamp, source, seq) order, the inputs that arrived since round r-1, then reports
    `agent.sync`; the clock source starts round r+1 once every event of round r has been
    delivered, and the next tick once a round produced nothing (a heartbeat is not
    something a round produced: wall time places it). That makes a whole
    multi-process session deterministic, not only each agent."""

    rate: float = 1.0
    round: int = 0
    expect: dict[str, dict[str, int]] = field(default_factory=dict)
    """Per agent, per source: how many events (other than clocks and hellos) the agent
    must have received before it runs this round. A small marker can overtake a large
    event on the wire; the agent waits for what the marker promises."""


UNCOUNTED_KINDS = frozenset({Clock.KIND, AgentHello.KIND})
"""Kinds a round marker's `expect` leaves out: clocks, and hellos (one said before an
agent subscribed never reaches it). Every other event an agent receives is counted."""


@event_kind("agent.sync")
@dataclass(frozen=True)
class AgentSync(Event):
    """Lockstep control, on `jisa-ctl/<session>/<agent>/agent_sync` (not recorded): the
    agent has run the round marked `tick_ns` (round `round`), has received `counts`
    events from each source (clocks and hellos not counted) and has published
    `published` events; its earliest pending timer is due at `next_timer_ns` (-1: none)."""

    tick_ns: int
    round: int
    published: int
    counts: dict[str, int]
    next_timer_ns: int = -1
    wants_ticks: bool = False
    """Whether the agent still needs every tick (a simulator that is still moving)."""


@event_kind("recorder.flushed")
@dataclass(frozen=True)
class RecorderFlushed(Event):
    """Recorder control, on `jisa-ctl/<session>/recorder/recorder_flushed` (not
    recorded): the recording on disk holds every source's events below `next_seq` that
    reached the recorder. The launcher keeps a copy of every event until it is
    acknowledged so, to hand a restarted recorder what its predecessor lost."""

    next_seq: dict[str, int]


@event_kind("timer.set")
@dataclass(frozen=True)
class TimerSet(Event):
    """A reducer asks its shell for a `timer.fired` input once the clock reaches due_ns."""

    timer_id: str
    due_ns: int
    purpose: str = ""


@event_kind("timer.cancel")
@dataclass(frozen=True)
class TimerCancel(Event):
    timer_id: str


@event_kind("timer.fired")
@dataclass(frozen=True)
class TimerFired(Event):
    timer_id: str
    due_ns: int
    purpose: str = ""


# ------------------------------------------------------------------ JISA interaction


@event_kind("help.request")
@dataclass(frozen=True)
class HelpRequest(Event):
    """An SC-based request for assistance (paper: SC-Interaction handler).

    `requester` is the agent that needs help; `payload` and `arrays` carry what the
    supervisor needs to judge (e.g. the temporary cluster image and the two responsible
    pieces). The coordinator offers the request to the supervisor under its own source
    *by reference* (`offer_of`): the same fields without `payload` and `arrays`, enough
    to order the offers and run the time-outs. Whoever judges or shows the request
    subscribes `jisa/<session>/*/help_request` and takes those from the requester's own
    `help.request` with the same `request_id` (`OriginalRequests`), which is always
    published before the offer; so the large arrays travel and are recorded once. The
    simulated supervisors reject an offer whose original never arrived with an `error`
    (stage `reducer`, type `MissingOriginal`); the console holds it until the original
    arrives (outside lockstep the offer can overtake it)."""

    request_id: str
    requester: str
    task: str
    sc_metric: str
    sc_value: float
    sc_threshold: float
    no_response_strategy: NoResponseStrategy
    timeout_ns: int
    blocking: bool
    default_decision: Literal["approve", "decline"] | None = None
    payload: JSONField = field(default_factory=dict)
    arrays: dict[str, Array(PAYLOAD_ARRAY)] = field(  # type: ignore[valid-type]
        default_factory=_empty_arrays
    )


@event_kind("help.response")
@dataclass(frozen=True)
class HelpResponse(Event):
    request_id: str
    decision: Decision
    responder: str
    edit: JSONField = field(default_factory=dict)
    edit_arrays: dict[str, Array(PAYLOAD_ARRAY)] = field(  # type: ignore[valid-type]
        default_factory=_empty_arrays
    )


@event_kind("help.timeout")
@dataclass(frozen=True)
class HelpTimeout(Event):
    """The coordinator applied the request's no-response strategy."""

    request_id: str
    strategy: NoResponseStrategy
    outcome: Literal["approve", "decline", "rerequest", "hold", "wait"]


@event_kind("intervention")
@dataclass(frozen=True)
class Intervention(Event):
    """An SA-based intervention from the supervisor, routed to the agent `target`."""

    intervention_id: str
    target: str
    body: InterventionBody
    responder: str = ""


@event_kind("supervisor.availability")
@dataclass(frozen=True)
class SupervisorAvailability(Event):
    """Whether a supervisor is there to answer (paper, conclusion: "JISA assumes the
    human to be available"). From the coordinator: its estimate, from the answers and
    the silences it has seen, of `supervisor`. From a supervisor: its own word (the
    console's "step away" and "back"), which the coordinator takes as it is. While the
    supervisors are away, the coordinator closes what can go on without an answer with
    its default; asking resumes when one of them answers again."""

    supervisor: str
    state: Literal["present", "away"]
    reason: str = ""


#: The JISA coordinator's agent id: requesters and supervisors hear it, not each other.
COORDINATOR = "coordinator"


def offer_of(request: HelpRequest) -> HelpRequest:
    """The coordinator's offer of `request` to the supervisor: the request by reference,
    every field but `payload` and `arrays` (who asked, the task, the SC figures, the
    no-response strategy and time-out, blocking, the default decision)."""
    return dataclasses.replace(request, payload={}, arrays={})


@dataclass
class OriginalRequests:
    """The agents' own `help.request`s by request id, for whoever receives the
    coordinator's offers (by reference) and needs their `payload` and `arrays`.

    Subscribe `jisa/<session>/*/help_request` (the agents' requests and the
    coordinator's offers), `keep` every request, `resolve` each offer (the original, or
    the `error` event that rejects the offer when the original never arrived) and
    `forget` a request once it is closed. A reducer that holds one has the originals in
    its recorded inputs, so replay resolves the same offers the same way."""

    requests: dict[str, HelpRequest] = field(default_factory=dict)

    def keep(self, env: Any) -> None:
        """Remember an agent's own request (`env` an `Envelope` of a `help.request`),
        only from its requester: the coordinator refuses any other, and so does this."""
        req = env.body
        if isinstance(req, HelpRequest) and env.source == req.requester:
            self.requests[req.request_id] = req

    def resolve(self, env: Any) -> HelpRequest | Error:
        """The original of the coordinator's offer `env`, or the `error` (stage
        `reducer`, type `MissingOriginal`) that rejects the offer."""
        offer = env.body
        assert isinstance(offer, HelpRequest)
        original = self.requests.get(offer.request_id)
        if original is not None and original.requester == offer.requester:
            return original
        return rejection(env, f"offer of request {offer.request_id!r} from "
                              f"{offer.requester!r} without its original: no help.request "
                              f"{offer.request_id!r} from {offer.requester!r} was received "
                              "before it (the offer carries no payload or arrays)",
                         error_type="MissingOriginal")

    def take(self, env: Any) -> HelpRequest | Error:
        """`resolve`, then `forget` the original unless it may be offered again (strategy
        `rerequest`): for a consumer that handles each offer once and does not follow the
        request to its close."""
        original = self.resolve(env)
        if isinstance(original, HelpRequest) and original.no_response_strategy != "rerequest":
            self.forget(original.request_id)
        return original

    def receive(self, env: Any) -> HelpRequest | Error | None:
        """Either half of a request as a supervisor sees it: an agent's own request is
        kept (None); the coordinator's offer gives its original (`take`) or the error."""
        if env.source != COORDINATOR:
            self.keep(env)
            return None
        return self.take(env)

    def forget(self, request_id: str) -> None:
        self.requests.pop(request_id, None)

    def __len__(self) -> int:
        return len(self.requests)


def routed_to_agents(session: str) -> tuple[str, str, str]:
    """What the coordinator routes to the agents that ask: the answers to their
    requests (`help.response`, `help.timeout`) and the supervisor's interventions."""
    return (key_expr(session, COORDINATOR, HelpResponse.STREAM),
            key_expr(session, COORDINATOR, HelpTimeout.STREAM),
            key_expr(session, COORDINATOR, Intervention.STREAM))


# ------------------------------------------------------------------ load scenarios


@event_kind("load.sample")
@dataclass(frozen=True)
class LoadSample(Event):
    """Synthetic traffic for the load scenarios and the bus benchmark."""

    index: int
    payload: bytes
