"""The SC-interaction handler's request table (paper: "SC-Interaction handler"): pure
bookkeeping of help requests from any number of agents, the order in which they are
offered to a supervisor, and the no-response strategies. No I/O, no clock: time is
passed in, time-outs come back as timer requests.

Theory of operation. A request arrives from an agent and is queued. At most
`max_offered` requests are offered to the supervisor at a time, in the order of the
queue policy (`interaction_cost.CostModel`): by the cost of waiting over the expected
answer time (`cost`), or blocking requests first, then by arrival (`arrival`, the
order of earlier recordings); ties by arrival, requester and request id (a total
order, so two runs offer in the same order). When an answer comes, the time from the
offer to it teaches the model how long the supervisor takes for that task.
The no-response clock of a request starts when it arrives (it is the agent's time-out,
whether or not the supervisor was busy). When it runs out:

| strategy            | on time-out                                                     |
|---------------------|-----------------------------------------------------------------|
| `wait`              | no time-out: wait for the answer                                |
| `rerequest`         | offer it again (re-arm the time-out), the agent keeps waiting   |
| `timeout_default`   | decide by the request's default decision and tell the agent     |
| `hold_and_continue` | no time-out: the agent goes on with other work meanwhile        |
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from bus_schema.events import HelpRequest
from coordinator.interaction_cost import CostModel


class RequestState(Enum):
    QUEUED = "queued"
    OFFERED = "offered"


@dataclass
class PendingRequest:
    request: HelpRequest
    """What is offered: the request by reference (`bus_schema.events.offer_of`)."""
    arrived_ns: int
    state: RequestState = RequestState.QUEUED
    offers: int = 0
    offered_ns: int | None = None
    """When it was last offered to the supervisor."""


class Closed(Enum):
    ANSWERED = "answered"
    TIMED_OUT = "timed out"


@dataclass
class RequestTable:
    max_offered: int = 1
    cost: CostModel = field(default_factory=CostModel)
    pending: dict[str, PendingRequest] = field(default_factory=dict)
    closed: dict[str, Closed] = field(default_factory=dict)

    def add(self, request: HelpRequest, now_ns: int) -> None:
        self.pending[request.request_id] = PendingRequest(request, now_ns)

    def knows(self, request_id: str) -> bool:
        return request_id in self.pending or request_id in self.closed

    def timer_id(self, request_id: str) -> str:
        return f"noresponse:{request_id}"

    def deadline(self, request_id: str, now_ns: int) -> int | None:
        """When the no-response strategy must act, or None if it never does."""
        r = self.pending[request_id].request
        if r.no_response_strategy in ("wait", "hold_and_continue") or r.timeout_ns <= 0:
            return None
        return now_ns + r.timeout_ns

    def priority(self, p: PendingRequest) -> tuple[float, int, str, str]:
        r = p.request
        return self.cost.key(r.task, r.blocking, p.arrived_ns, r.requester, r.request_id)

    def offer_next(self, now_ns: int) -> list[PendingRequest]:
        """Requests to offer now, in priority order, to fill the supervisor's slots."""
        offered = sum(1 for p in self.pending.values() if p.state is RequestState.OFFERED)
        queued = sorted((p for p in self.pending.values() if p.state is RequestState.QUEUED),
                        key=self.priority)
        out = queued[: max(0, self.max_offered - offered)]
        for p in out:
            p.state = RequestState.OFFERED
            p.offers += 1
            p.offered_ns = now_ns
        return out

    def close(self, request_id: str, how: Closed, now_ns: int | None = None) -> PendingRequest:
        """Close a request; an answer at `now_ns` to an offered one teaches the cost
        model the supervisor's answer time for its task."""
        self.closed[request_id] = how
        p = self.pending.pop(request_id)
        if how is Closed.ANSWERED and now_ns is not None and p.offered_ns is not None:
            self.cost.service.observe(p.request.task, now_ns - p.offered_ns)
        return p

    def queue_order(self) -> list[str]:
        return [p.request.request_id for p in sorted(self.pending.values(),
                                                     key=self.priority)]
