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
from collections.abc import Callable, Mapping, Sequence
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
    SupervisorAvailability,
    TimerCancel,
    TimerFired,
    TimerSet,
    offer_of,
    rejection,
)
from bus_schema.puzzle import is_placement
from bus_schema.tasks import EDIT_TASKS, MERGE_APPROVAL

from .availability import DECIDES_ALONE, TIMER_PREFIX, Availability, presence_timer_id
from .interaction_cost import CostModel
from .sa_handler import route_error
from .sc_handler import Closed, PendingRequest, RequestState, RequestTable

COORDINATOR_ID = "coordinator"
EDIT_SHAPES: dict[str, tuple[Callable[[Any], bool], str]] = {
    MERGE_APPROVAL: (is_placement, "the single piece's cell {y, x, turns} (integers, "
                                     "turns 0..3)"),
}
"""What an edit of a task must look like, where the coordinator can tell: one that does
not is refused, so the request stays open for a proper answer."""
MAX_TIMEOUT_NS = (1 << 63) - 1
"""A request's time-out must fit the stamps (a time-out timer past 2^64 ns would not
even encode)."""


@dataclass
class CoordinatorState:
    supervisors: frozenset[str]
    edit_tasks: frozenset[str]
    table: RequestTable
    kinds: dict[str, str] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)
    map_edits: list[Intervention] = field(default_factory=list)
    presence: Availability = field(default_factory=Availability)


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
            presence=Availability.from_config(config),
        )

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        own = (key_expr(session, "*", SupervisorAvailability.STREAM),) \
            if Availability.from_config(config).enabled else ()
        return (*(key_expr(session, "*", s) for s in (
            HelpRequest.STREAM, HelpResponse.STREAM, Intervention.STREAM, AgentHello.STREAM)),
            key_expr(session, "launcher", SessionStart.STREAM), *own)

    def digest(self, state: CoordinatorState) -> str:
        parts: tuple[Any, ...] = (state.table.queue_order(),
                                  sorted(state.table.closed.items()),
                                  sorted(state.counts.items()), len(state.map_edits))
        if state.table.cost.policy != "arrival":  # earlier recordings' digests stay
            parts += (state.table.cost.summary(),)
        if state.presence.enabled:  # its patience follows the learned answer times too
            parts += (*state.presence.digest_part(), state.table.cost.summary())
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
            for agent, kind in (kinds.items() if isinstance(kinds, dict) else ()):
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
        if isinstance(body, SupervisorAvailability) and state.presence.enabled:
            return state, self._said(state, env, body)
        return state, ()

    def _offer(self, state: CoordinatorState, now_ns: int) -> list[Event]:
        out: list[Event] = []
        for p in state.table.offer_next(now_ns):
            out.append(p.request)
            state.counts["offered"] += 1
            if state.presence.enabled:
                out.append(self._presence_timer(state, p, now_ns))
        return out

    # ------------------------------------------------------------ availability

    def _set_away(self, state: CoordinatorState, reason: str,
                  who: frozenset[str] | None = None) -> list[Event]:
        """Take `who` (every supervisor by default) to be away; when all are, close at
        once what can go on without an answer (`availability` module). The silences
        that led here were an absence, not a present person's: they do not count."""
        state.presence.streak = 0
        out: list[Event] = []
        for sup in sorted(who if who is not None else state.supervisors):
            if sup not in state.presence.away:
                state.presence.away[sup] = reason
                state.counts["away"] += 1
                out.append(SupervisorAvailability(sup, "away", reason))
        return out + self._close_for_absence(state)

    def _set_present(self, state: CoordinatorState, sup: str, reason: str, now_ns: int
                     ) -> list[Event]:
        """`sup` showed they are there. Back from away, the requests already before the
        supervisors get their patience afresh from now (their timers may have fired, or
        would fire, for an absence that is over)."""
        state.presence.seen_present()
        if state.presence.away.pop(sup, None) is None:
            return []
        state.counts["back"] += 1
        state.presence.since_ns = now_ns
        out: list[Event] = [SupervisorAvailability(sup, "present", reason)]
        for p in state.table.pending.values():
            if p.offered_ns is not None and p.state is RequestState.OFFERED:
                out.append(self._presence_timer(state, p, now_ns))
        return out

    @staticmethod
    def _presence_timer(state: CoordinatorState, p: PendingRequest, from_ns: int
                        ) -> TimerSet:
        patience = state.presence.patience_ns(state.table.cost.expected_service_s(
            p.request.task))
        return TimerSet(presence_timer_id(p.request.request_id), from_ns + patience,
                        "presence")

    @staticmethod
    def _cancel_presence(state: CoordinatorState, p: PendingRequest) -> list[Event]:
        """A closed request's presence timer, if it had one."""
        if not state.presence.enabled or p.offered_ns is None:
            return []
        return [TimerCancel(presence_timer_id(p.request.request_id))]

    def _close_for_absence(self, state: CoordinatorState) -> list[Event]:
        if not state.presence.all_away(state.supervisors):
            return []
        out: list[Event] = []
        for rid in state.table.queue_order():
            req = state.table.pending[rid].request
            if req.no_response_strategy not in DECIDES_ALONE:
                continue  # it waits, or its agent goes on meanwhile: as its strategy says
            closed = state.table.close(rid, Closed.TIMED_OUT)
            state.counts[f"away_default:{req.task}"] += 1
            out += self._cancel_presence(state, closed)
            if req.timeout_ns > 0:
                out.append(TimerCancel(state.table.timer_id(rid)))
            out.append(HelpTimeout(rid, req.no_response_strategy,
                                   req.default_decision or "approve"))
        return out

    def _said(self, state: CoordinatorState, env: Envelope, said: SupervisorAvailability
              ) -> list[Event]:
        """A supervisor's own word on its availability (the console's step away)."""
        if env.source not in state.supervisors or said.supervisor != env.source:
            return [_reject(env, f"{env.source!r} cannot speak for the availability of "
                                 f"{said.supervisor!r}")]
        if said.state == "away":
            return self._set_away(state, said.reason or "stepped away",
                                  frozenset((env.source,))) + self._offer(state, env.stamp_ns)
        return self._set_present(state, env.source, said.reason or "back", env.stamp_ns) + \
            self._offer(state, env.stamp_ns)

    # ------------------------------------------------------------ SC handler

    def _request(self, state: CoordinatorState, env: Envelope, req: HelpRequest) -> list[Event]:
        if env.source in state.supervisors:
            return [_reject(env, "a supervisor cannot ask for help")]
        if req.requester != env.source:
            return [_reject(env, f"request names requester {req.requester!r} but comes from "
                                 f"{env.source!r}")]
        if state.table.knows(req.request_id):
            return [_reject(env, f"request id {req.request_id!r} was already used")]
        if req.timeout_ns > MAX_TIMEOUT_NS:
            return [_reject(env, f"a time-out of {req.timeout_ns} ns is past the end of "
                                 "simulated time (2^63 - 1 ns)")]
        # Kept and offered by reference: the payload and arrays stay in the agent's own
        # request, which the supervisor receives too (`bus_schema.events.offer_of`).
        state.table.add(offer_of(req), env.stamp_ns)
        state.counts[f"requests:{req.task}"] += 1
        if state.presence.enabled and state.presence.all_away(state.supervisors) and \
                req.no_response_strategy in DECIDES_ALONE:
            # Nobody to ask: it goes on with its default at once (no time-out was armed).
            state.table.close(req.request_id, Closed.TIMED_OUT)
            state.counts[f"away_default:{req.task}"] += 1
            return [HelpTimeout(req.request_id, req.no_response_strategy,
                                req.default_decision or "approve")]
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
            # A late answer is still a person at the desk: present again, asking resumes.
            back = self._set_present(state, env.source, f"answered {rid} late",
                                     env.stamp_ns) if state.presence.enabled and how else []
            return [*back, _reject(env, f"response rejected: {why}"),
                    *(self._offer(state, env.stamp_ns) if back else [])]
        task = state.table.pending[rid].request.task
        if resp.decision == "edit" and task not in state.edit_tasks:
            return [_reject(env, f"a {task} request takes approve or decline, not edit")]
        shape = EDIT_SHAPES.get(task) if resp.decision == "edit" else None
        if shape is not None and not shape[0](resp.edit):
            return [_reject(env, f"a {task} edit is {shape[1]}, not {resp.edit}")]
        pending = state.table.close(rid, Closed.ANSWERED, env.stamp_ns)
        state.counts[f"{resp.decision}:{task}"] += 1
        out: list[Event] = []
        if state.presence.enabled:
            state.presence.observe_close(answered=True)
            out += self._cancel_presence(state, pending)
            out += self._set_present(state, env.source, f"answered {rid}", env.stamp_ns)
        if pending.request.timeout_ns > 0 and \
                pending.request.no_response_strategy in ("rerequest", "timeout_default"):
            out.append(TimerCancel(state.table.timer_id(rid)))
        out.append(dataclasses.replace(resp, responder=resp.responder or env.source))
        return out + self._offer(state, env.stamp_ns)

    def _timeout(self, state: CoordinatorState, env: Envelope, fired: TimerFired
                 ) -> list[Event]:
        if fired.timer_id.startswith(TIMER_PREFIX):
            return self._patience_out(state, env, fired.timer_id[len(TIMER_PREFIX):])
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
        out: list[Event] = [*self._cancel_presence(state, pending),
                            HelpTimeout(rid, req.no_response_strategy, outcome)]
        # A silence: the offer was before the supervisor for at least the usual answer
        # time (one offered just as its time-out fell says nothing).
        if state.presence.enabled and pending.offered_ns is not None and \
                not state.presence.all_away(state.supervisors) and \
                env.stamp_ns - pending.offered_ns >= \
                state.table.cost.expected_service_s(req.task) * 1e9 and \
                state.presence.observe_close(answered=False):
            out += self._set_away(state, f"{state.presence.streak} offers in "
                                  "a row went unanswered")
        return out + self._offer(state, env.stamp_ns)

    def _patience_out(self, state: CoordinatorState, env: Envelope, rid: str) -> list[Event]:
        """An offer's presence timer: still unanswered, the supervisors are away."""
        pending = state.table.pending.get(rid)
        if not state.presence.enabled or pending is None or pending.offered_ns is None or \
                state.presence.all_away(state.supervisors):
            return []
        # Patience counts from the offer, or from the supervisors' return if later; the
        # learned answer time may have grown since the timer was set.
        start = max(pending.offered_ns, state.presence.since_ns)
        due = start + state.presence.patience_ns(
            state.table.cost.expected_service_s(pending.request.task))
        if env.stamp_ns < due:
            return [TimerSet(presence_timer_id(rid), due, "presence")]
        waited = env.stamp_ns - start
        return self._set_away(state,
                              f"no answer to {rid} in {waited / 1e9:.0f} s") + \
            self._offer(state, env.stamp_ns)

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
        back = self._set_present(state, env.source, f"intervened ({iv.intervention_id})",
                                 env.stamp_ns) if state.presence.enabled else []
        routed = dataclasses.replace(iv, responder=iv.responder or env.source)
        if iv.target == COORDINATOR_ID:
            state.map_edits.append(routed)
            return [*back]
        return [*back, routed]
