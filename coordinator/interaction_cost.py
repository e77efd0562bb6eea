"""The cost of waiting for the supervisor, and the order it gives the coordinator's queue
(paper, conclusion: "the cost of each interaction over its benefit is not evaluated").

Theory of operation. One supervisor answers one request at a time. While a request
waits, its requester pays for the wait: a stopped robot (a blocking `pose_estimation`
request) loses mapping time and risks its filter; a paused puzzle loses nothing but its
own progress. Each task declares a **cost of waiting** `c` (cost units per simulated
second its requester waits, `wait_cost`) and the coordinator learns, per task, the
**expected time the supervisor takes to answer** `s` (from offer to answer, a running
mean of the answers it has seen, started from `prior_service_s` with the weight of
`prior_answers` answers). Serving the queue in decreasing `c / s` (the c-mu rule, or
Smith's rule) minimises the total cost of waiting of the requests queued at one time:
a stopped robot goes before a puzzle merge, and a task the person answers at a glance
goes before one of the same cost that takes them long. Ties keep arrival order, then
requester and request id: a total order, so two runs offer in the same order.

What is learned is the coordinator's state (fed only by recorded events), so replay
reproduces it. `queue_policy` "arrival" is the order of earlier recordings (blocking
first, then arrival) and the default when a recorded config does not name a policy.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from bus_schema.tasks import (
    HMD_RELOCALIZE,
    MAP_AREA,
    MERGE_APPROVAL,
    POSE_ESTIMATION,
    TRIM_APPROVAL,
)

QueuePolicy = Literal["arrival", "cost"]
QUEUE_POLICIES: tuple[str, ...] = ("arrival", "cost")

#: Cost of waiting per simulated second, per task (cost units: a puzzle agent paused
#: for a second is 1). A robot or headset stopped until the answer costs ten times a
#: paused puzzle; a request the agent does not wait for (map_area) costs little.
DEFAULT_WAIT_COST: dict[str, float] = {
    POSE_ESTIMATION: 10.0,
    HMD_RELOCALIZE: 10.0,
    MERGE_APPROVAL: 1.0,
    TRIM_APPROVAL: 1.0,
    MAP_AREA: 0.1,
}
#: A task no one declared: as a paused puzzle if blocking, as map_area if not.
UNDECLARED_BLOCKING, UNDECLARED_NON_BLOCKING = 1.0, 0.1
DEFAULT_PRIOR_SERVICE_S = 5.0
DEFAULT_PRIOR_ANSWERS = 2.0


class CostConfigError(ValueError):
    """A coordinator config whose cost model cannot be used (says which key and why)."""


@dataclass
class ServiceTimes:
    """Per task: answers seen and their total time (simulated ns, offer to answer)."""

    answers: dict[str, int] = field(default_factory=dict)
    total_ns: dict[str, int] = field(default_factory=dict)

    def observe(self, task: str, waited_ns: int) -> None:
        self.answers[task] = self.answers.get(task, 0) + 1
        self.total_ns[task] = self.total_ns.get(task, 0) + max(0, int(waited_ns))


@dataclass
class CostModel:
    policy: QueuePolicy = "arrival"
    wait_cost: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WAIT_COST))
    prior_service_s: float = DEFAULT_PRIOR_SERVICE_S
    prior_answers: float = DEFAULT_PRIOR_ANSWERS
    service: ServiceTimes = field(default_factory=ServiceTimes)

    @staticmethod
    def from_config(config: Mapping[str, Any]) -> CostModel:
        """The model a coordinator config names (`queue_policy`, `wait_cost` as a
        mapping task -> cost per second that overrides the defaults, `prior_service_s`,
        `prior_answers`); a bad value raises `CostConfigError` naming it."""
        policy = config.get("queue_policy", "arrival")
        if policy not in QUEUE_POLICIES:
            raise CostConfigError(f"queue_policy must be one of {', '.join(QUEUE_POLICIES)}, "
                                  f"not {policy!r}")
        costs = dict(DEFAULT_WAIT_COST)
        given = config.get("wait_cost", {})
        if not isinstance(given, Mapping):
            raise CostConfigError("wait_cost must map task names to costs per second")
        for task, cost in given.items():
            if not isinstance(task, str) or isinstance(cost, bool) or \
                    not isinstance(cost, int | float) or not cost >= 0:
                raise CostConfigError(f"wait_cost[{task!r}] must be a number >= 0, "
                                      f"not {cost!r}")
            costs[task] = float(cost)
        prior_s = config.get("prior_service_s", DEFAULT_PRIOR_SERVICE_S)
        prior_n = config.get("prior_answers", DEFAULT_PRIOR_ANSWERS)
        for name, value in (("prior_service_s", prior_s), ("prior_answers", prior_n)):
            if isinstance(value, bool) or not isinstance(value, int | float) or \
                    not value > 0:
                raise CostConfigError(f"{name} must be a number > 0, not {value!r}")
        return CostModel(policy, costs, float(prior_s), float(prior_n))

    def cost_per_s(self, task: str, blocking: bool) -> float:
        if task in self.wait_cost:
            return self.wait_cost[task]
        return UNDECLARED_BLOCKING if blocking else UNDECLARED_NON_BLOCKING

    def expected_service_s(self, task: str) -> float:
        """The prior mean pulled toward the answers seen (a shrunk running mean)."""
        n = self.service.answers.get(task, 0)
        seen_s = self.service.total_ns.get(task, 0) / 1e9
        return (self.prior_service_s * self.prior_answers + seen_s) / (self.prior_answers + n)

    def index(self, task: str, blocking: bool) -> float:
        """The c-mu index: cost of waiting per second over the expected answer time."""
        return self.cost_per_s(task, blocking) / max(self.expected_service_s(task), 1e-3)

    def key(self, task: str, blocking: bool, arrived_ns: int, requester: str,
            request_id: str) -> tuple[float, int, str, str]:
        """Sort key of a queued request: smaller is offered first."""
        if self.policy == "arrival":
            return (0.0 if blocking else 1.0, arrived_ns, requester, request_id)
        return (-self.index(task, blocking), arrived_ns, requester, request_id)

    def summary(self) -> dict[str, Any]:
        """What the model has learned, for digests and reports."""
        return {task: (self.service.answers[task], self.service.total_ns[task])
                for task in sorted(self.service.answers)}
