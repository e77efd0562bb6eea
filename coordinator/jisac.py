"""The JISA coordinator (JISAC) as a reducer: the SC-interaction handler (help requests
from any number of agents, offered to the supervisor in priority order and by reference,
no-response strategies on simulated-time timers) and the SA-interaction handler (interventions
validated and routed to the agent that owns their target).

Everything it rejects becomes an `error` event (stage `route`) naming the offending
input; its state is then unchanged.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from bus_schema import Envelope, Event, key_expr
from bus_schema.events import (
    AgentHello,
    Error,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
    SessionStart,
    TimerCancel,
    TimerFired,
    TimerSet,
    offer_of,
    rejection,
)

from .interaction_cost import CostModel
from .sa_handler import route_error
from .sc_handler import Closed, RequestTable

COORDINATOR_ID = "coordinator"
EDIT_TASKS = ("trim_approval", "pose_estimation", "hmd_relocalize")


@dataclass
class CoordinatorState:
    supervisors: frozenset[str]
    edit_tasks: frozenset[str]
    table: RequestTable
    kinds: dict[str, str] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)
    map_edits: list[Intervention] = field(default_factory=list)


def _reject(env: Envelope, reason: str, error_type: str = "RouteError") -> Error:
    return rejection(env, reason, stage="route", error_type=error_type)


class Coordinator:
    kind = "coordinator"
    wants_clock = False

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> CoordinatorState:
        return CoordinatorState(
            supervisors=frozenset(config.get("supervisors", ("supervisor",))),
            edit_tasks=frozenset(config.get("edit_tasks", EDIT_TASKS)),
            table=RequestTable(max_offered=int(config.get("max_offered", 1)),
                               cost=CostModel.from_config(config)),
        )

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return (*(key_expr(session, "*", s) for s in (
            HelpRequest.STREAM, HelpResponse.STREAM, Intervention.STREAM, AgentHello.STREAM)),
            key_expr(session, "launcher", SessionStart.STREAM))

    def digest(self, state: CoordinatorState) -> str:
        parts: tuple[Any, ...] = (state.table.queue_order(),
                                  sorted(state.table.closed.items()),
                                  sorted(state.counts.items()), len(state.map_edits))
        if state.table.cost.policy != "arrival":  # earlier recordings' digests stay
            parts += (state.table.cost.summary(),)
        text = repr(parts)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # ------------------------------------------------------------ dispatch

    def step(self, state: CoordinatorState, env: Envelope
             ) -> tuple[CoordinatorState, Sequence[Event]]:
        body = env.body
        if isinstance(body, AgentHello):
            state.kinds[env.source] = body.agent_kind
            return state, ()
        if isinstance(body, SessionStart):
            # The plan's kinds: an agent's hello may have gone out before we subscribed.
            kinds = body.config.get("agent_kinds", {}) if isinstance(body.config, dict) else {}
            for agent, kind in kinds.items():
                if isinstance(agent, str) and isinstance(kind, str):
                    state.kinds.setdefault(agent, kind)
            return state, ()
        if isinstance(body, HelpRequest):
            return state, self._request(state, env, body)
        if isinstance(body, HelpResponse):
            return state, self._response(state, env, body)
        if isinstance(body, TimerFired):
            return state, self._timeout(state, env, body)
        if isinstance(body, Intervention):
            return state, self._intervention(state, env, body)
        return state, ()

    def _offer(self, state: CoordinatorState, now_ns: int) -> list[Event]:
        out: list[Event] = []
        for p in state.table.offer_next(now_ns):
            out.append(p.request)
            state.counts["offered"] += 1
        return out

    # ------------------------------------------------------------ SC handler

    def _request(self, state: CoordinatorState, env: Envelope, req: HelpRequest) -> list[Event]:
        if env.source in state.supervisors:
            return [_reject(env, "a supervisor cannot ask for help")]
        if req.requester != env.source:
            return [_reject(env, f"request names requester {req.requester!r} but comes from "
                                 f"{env.source!r}")]
        if state.table.knows(req.request_id):
            return [_reject(env, f"request id {req.request_id!r} was already used")]
        # Kept and offered by reference: the payload and arrays stay in the agent's own
        # request, which the supervisor receives too (`bus_schema.events.offer_of`).
        state.table.add(offer_of(req), env.stamp_ns)
        state.counts[f"requests:{req.task}"] += 1
        out: list[Event] = []
        due = state.table.deadline(req.request_id, env.stamp_ns)
        if due is not None:
            out.append(TimerSet(state.table.timer_id(req.request_id), due, "no-response"))
        return out + self._offer(state, env.stamp_ns)

    def _response(self, state: CoordinatorState, env: Envelope, resp: HelpResponse
                  ) -> list[Event]:
        if env.source not in state.supervisors:
            return [_reject(env, f"{env.source!r} is not a supervisor of this session")]
        rid = resp.request_id
        if rid not in state.table.pending:
            how = state.table.closed.get(rid)
            why = f"request {rid!r} was already {how.value}" if how else f"no request {rid!r}"
            return [_reject(env, f"response rejected: {why}")]
        task = state.table.pending[rid].request.task
        if resp.decision == "edit" and task not in state.edit_tasks:
            return [_reject(env, f"a {task} request takes approve or decline, not edit")]
        pending = state.table.close(rid, Closed.ANSWERED, env.stamp_ns)
        state.counts[f"{resp.decision}:{task}"] += 1
        out: list[Event] = []
        if pending.request.timeout_ns > 0 and \
                pending.request.no_response_strategy in ("rerequest", "timeout_default"):
            out.append(TimerCancel(state.table.timer_id(rid)))
        out.append(dataclasses.replace(resp, responder=resp.responder or env.source))
        return out + self._offer(state, env.stamp_ns)

    def _timeout(self, state: CoordinatorState, env: Envelope, fired: TimerFired
                 ) -> list[Event]:
        prefix = "noresponse:"
        if not fired.timer_id.startswith(prefix):
            return []
        rid = fired.timer_id[len(prefix):]
        pending = state.table.pending.get(rid)
        if pending is None:
            return []
        req = pending.request
        if req.no_response_strategy == "rerequest":
            state.counts[f"rerequest:{req.task}"] += 1
            pending.offers += 1
            return [HelpTimeout(rid, "rerequest", "rerequest"), req,
                    TimerSet(state.table.timer_id(rid), env.stamp_ns + req.timeout_ns,
                             "no-response")]
        state.table.close(rid, Closed.TIMED_OUT)
        outcome = req.default_decision or "approve"
        state.counts[f"timeout:{req.task}"] += 1
        return [HelpTimeout(rid, req.no_response_strategy, outcome),
                *self._offer(state, env.stamp_ns)]

    # ------------------------------------------------------------ SA handler

    def _intervention(self, state: CoordinatorState, env: Envelope, iv: Intervention
                      ) -> list[Event]:
        if env.source not in state.supervisors:
            return [_reject(env, f"{env.source!r} is not a supervisor: only a supervisor "
                                 "intervenes")]
        target_kind = "coordinator" if iv.target == COORDINATOR_ID else \
            state.kinds.get(iv.target)
        why = route_error(type(iv.body).TYPE, iv.target, target_kind)
        if why is not None:
            return [_reject(env, why)]
        state.counts[f"intervention:{type(iv.body).TYPE}"] += 1
        routed = dataclasses.replace(iv, responder=iv.responder or env.source)
        if iv.target == COORDINATOR_ID:
            state.map_edits.append(routed)
            return []
        return [routed]
