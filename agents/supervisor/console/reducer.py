"""The console supervisor as a reducer: the same events in and out as the simulated
supervisor, but the decisions come from a person.

`step` consumes what the coordinator offers and tells (help requests, time-outs, routed
responses and interventions, its errors), what the puzzle agents show (tasks,
clusters), what the SLAM agents show (the global map's deltas, the robot's estimate,
where the headset is), who is alive (hellos, heartbeats, byes) and whether the
coordinator thinks the supervisors are there (`supervisor.availability`); `act` turns one
action of the person (`protocol.UiAction`) into at most one bus event, or into a
reason why not. Both are pure: no clock, no I/O.

This module keeps what is common to every application: the help requests offered and
answered, the agents table, the supervisors' presence, the log, the revision and the
numbering of interventions. What is particular to one application is in its own
module, which knows only its own view: `puzzle_view.py` (the puzzles, deletions, where
a merge goes) and `slam_view.py` (the global map, the robot's estimate, map edits, the
map builder, walks, pose corrections). Each folds its events and checks the person's
actions against its view; this reducer logs what they say and numbers what they send.

The web server (`server.py`) calls `act` on the shell thread and publishes its outputs
through the agent's output port, so the recording holds the person's decisions as this
agent's outputs (see docs/console.md on replay).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from bus_schema import Envelope, Event, key_expr
from bus_schema.events import (
    COORDINATOR,
    AgentBye,
    AgentHeartbeat,
    AgentHello,
    Error,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
    OriginalRequests,
    SessionStart,
    SupervisorAvailability,
    routed_to_agents,
)
from bus_schema.interventions import InterventionBody
from bus_schema.tasks import (
    HMD_RELOCALIZE,
    MAP_AREA,
    MERGE_APPROVAL,
    POSE_ESTIMATION,
    POSE_TASKS,
    TRIM_APPROVAL,
)

from . import puzzle_view, slam_view
from .protocol import (
    CorrectPoseAction,
    Delete,
    Finish,
    MapEdit,
    Mapper,
    Respond,
    SetAvailability,
    UiAction,
    Walk,
)
from .puzzle_view import PuzzleView
from .slam_view import SlamView

LOG_LIMIT = 500
TASK_DECISIONS = {MERGE_APPROVAL: ("approve", "decline", "edit"),
                  TRIM_APPROVAL: ("approve", "edit"),
                  POSE_ESTIMATION: ("approve", "edit"),
                  HMD_RELOCALIZE: ("approve", "edit"),
                  MAP_AREA: ("approve", "decline")}


@dataclass
class Offered:
    request: HelpRequest
    """The requesting agent's own request (the coordinator offers it by reference)."""
    arrived_ns: int  # when the request reached the coordinator (its priority order)
    deadline_ns: int
    """When the coordinator applies the no-response strategy (-1: never)."""
    offered_ns: int = 0
    """When the offer reached this console (its first offer, if offered again)."""


@dataclass
class AgentView:
    kind: str = "?"
    status: str = "planned"
    """planned (in the session plan, not heard yet), alive, or gone (said bye)."""
    last_stamp_ns: int = 0
    last_wall_ns: int = 0
    detail: str = ""


@dataclass
class Presence:
    """Whether the coordinator thinks a supervisor is there (`supervisor.availability`;
    present until it says otherwise)."""

    state: str = "present"
    reason: str = ""
    since_ns: int = 0
    said: str | None = None
    """This console's own last word (step away, back) while the coordinator has not
    published an estimate since."""


@dataclass
class Served:
    """What this person's time bought one agent: its requests they answered, the
    simulated time from each offer reaching the console to the answer, and its requests
    closed without them (time-outs, defaults while away)."""

    answered: int = 0
    spent_ns: int = 0
    alone: int = 0


@dataclass
class ConsoleState:
    agent_id: str
    arrived: dict[str, int] = field(default_factory=dict)
    originals: OriginalRequests = field(default_factory=OriginalRequests)
    """The agents' own requests (payload, arrays) until the coordinator closes them."""
    early_offers: dict[str, Envelope] = field(default_factory=dict)
    """Offers that came before the request they refer to (a console not in lockstep)."""
    pending: dict[str, Offered] = field(default_factory=dict)
    answered: dict[str, str] = field(default_factory=dict)
    """Decisions sent and not yet confirmed by the coordinator."""
    closed: dict[str, str] = field(default_factory=dict)
    puzzles: dict[str, PuzzleView] = field(default_factory=dict)
    log: list[dict[str, Any]] = field(default_factory=list)
    slam: SlamView = field(default_factory=SlamView)
    agents: dict[str, AgentView] = field(default_factory=dict)
    presence: dict[str, Presence] = field(default_factory=dict)
    """The coordinator's estimate of each supervisor it spoke about (this one included)."""
    served: dict[str, Served] = field(default_factory=dict)
    """Per requesting agent (`Served`)."""
    requesters: dict[str, str] = field(default_factory=dict)
    """Open requests seen (own request or offer) -> their requester."""
    sent_ns: dict[str, int] = field(default_factory=dict)
    """When this console sent its answer to an open request."""
    interventions: int = 0
    revision: int = 0


def _log(state: ConsoleState, stamp_ns: int, level: str, text: str) -> None:
    state.log.append({"t": round(stamp_ns / 1e9, 3), "level": level, "text": text})
    del state.log[:-LOG_LIMIT]


class ConsoleSupervisor:
    kind = "console"
    wants_clock = False
    shell = "agents.supervisor.console.server:ConsoleShell"
    """The shell that runs this reducer with its web server (see `run_agent`)."""
    replayable = False
    """`jisa replay --verify` does not re-derive its outputs: they are a person's."""

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> ConsoleState:
        return ConsoleState(agent_id=agent_id)

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return (
            key_expr(session, "*", HelpRequest.STREAM),
            *routed_to_agents(session),
            key_expr(session, "*", Error.STREAM),
            *puzzle_view.subscriptions(session),
            *slam_view.subscriptions(session),
            key_expr(session, "*", AgentHello.STREAM),
            key_expr(session, "*", AgentHeartbeat.STREAM),
            key_expr(session, "*", AgentBye.STREAM),
            key_expr(session, "launcher", SessionStart.STREAM),
            key_expr(session, COORDINATOR, SupervisorAvailability.STREAM),
        )

    def digest(self, state: ConsoleState) -> str:
        text = repr((sorted(state.pending), sorted(state.closed.items()),
                     sorted(state.answered.items()), state.interventions, len(state.log),
                     sorted((k, v.state, v.said) for k, v in state.presence.items()),
                     sorted((k, v.answered, v.spent_ns, v.alone)
                            for k, v in state.served.items())))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # ------------------------------------------------------------ what the bus says

    @staticmethod
    def _offer(state: ConsoleState, env: Envelope, now_ns: int) -> None:
        """The coordinator's offer `env` on the page, with the agent's own request. A
        console that joined without lockstep can get the offer before the request it
        refers to (they come from two publishers): it holds the offer until then."""
        b = env.body
        assert isinstance(b, HelpRequest)
        original = state.originals.resolve(env)
        if isinstance(original, Error):
            state.early_offers[b.request_id] = env
            _log(state, now_ns, "request", f"offered: {b.request_id} ({b.task} from "
                 f"{b.requester}), shown when the request itself arrives")
            return
        start = state.arrived.get(b.request_id, env.stamp_ns)
        before = state.pending.get(b.request_id)
        again = before is not None
        state.requesters[b.request_id] = original.requester
        state.pending[b.request_id] = Offered(
            original, start, start + b.timeout_ns if b.timeout_ns > 0 else -1,
            before.offered_ns if before is not None else now_ns)
        _log(state, now_ns, "request",
             f"{'re-offered' if again else 'offered'}: {b.request_id} ({b.task} from "
             f"{b.requester}, SC {b.sc_value:.2f} < {b.sc_threshold:.2f})"
             if b.task == MERGE_APPROVAL else
             f"offered: {b.request_id} ({b.task} from {b.requester})")

    def step(self, state: ConsoleState, env: Envelope) -> tuple[ConsoleState, Sequence[Event]]:
        b = env.body
        if isinstance(b, AgentHello | AgentHeartbeat | AgentBye | SessionStart):
            self._alive(state, env)
            return state, ()
        state.revision += 1
        if isinstance(b, slam_view.EVENTS):
            line = slam_view.fold(state.slam, env)
            if line is not None:
                _log(state, env.stamp_ns, *line)
        elif isinstance(b, HelpRequest):
            if env.source != COORDINATOR:
                state.arrived.setdefault(b.request_id, env.stamp_ns)
                if b.request_id not in state.closed:
                    state.originals.keep(env)
                    if env.source == b.requester:
                        state.requesters.setdefault(b.request_id, b.requester)
                    early = state.early_offers.pop(b.request_id, None)
                    if early is not None:
                        self._offer(state, early, env.stamp_ns)
            elif b.request_id not in state.closed:
                self._offer(state, env, env.stamp_ns)
        elif isinstance(b, HelpResponse) and env.source == COORDINATOR:
            offered = state.pending.pop(b.request_id, None)
            sent_ns = state.sent_ns.pop(b.request_id, env.stamp_ns)
            state.requesters.pop(b.request_id, None)
            if b.responder == state.agent_id and offered is not None:
                # this person's answer (another supervisor's is not their time)
                served = state.served.setdefault(offered.request.requester, Served())
                served.answered += 1
                served.spent_ns += max(sent_ns - offered.offered_ns, 0)
            state.early_offers.pop(b.request_id, None)
            state.originals.forget(b.request_id)
            state.answered.pop(b.request_id, None)
            state.closed[b.request_id] = f"answered {b.decision} by {b.responder}"
            _log(state, env.stamp_ns, "response",
                 f"{b.request_id}: {b.decision} by {b.responder} (routed)")
        elif isinstance(b, HelpTimeout) and env.source == COORDINATOR:
            offered = state.pending.get(b.request_id)
            if b.outcome == "rerequest" and offered is not None:
                offered.deadline_ns = env.stamp_ns + offered.request.timeout_ns
            else:
                requester = state.requesters.pop(b.request_id, None)
                if requester is not None and b.request_id not in state.closed:
                    state.served.setdefault(requester, Served()).alone += 1
                state.pending.pop(b.request_id, None)
                state.early_offers.pop(b.request_id, None)
                state.originals.forget(b.request_id)
                state.answered.pop(b.request_id, None)
                state.sent_ns.pop(b.request_id, None)
                state.closed[b.request_id] = f"timed out ({b.strategy}: {b.outcome})"
            _log(state, env.stamp_ns, "timeout",
                 f"{b.request_id}: no response, {b.strategy} -> {b.outcome}")
        elif isinstance(b, SupervisorAvailability) and env.source == COORDINATOR:
            self._presence(state, env.stamp_ns, b)
        elif isinstance(b, Intervention) and env.source == COORDINATOR:
            _log(state, env.stamp_ns, "intervention",
                 f"{b.intervention_id} routed to {b.target}: {type(b.body).TYPE}")
        elif isinstance(b, Error):
            mine = b.rejected_id is not None and b.rejected_id[0] == state.agent_id
            if mine or env.source in state.puzzles or env.source == COORDINATOR:
                _log(state, env.stamp_ns, "error",
                     f"{env.source} rejected {'your' if mine else 'an'} event"
                     f"{' ' + b.rejected_key.rsplit('/', 1)[-1] if b.rejected_key else ''}: "
                     f"{b.reason}")
        elif isinstance(b, puzzle_view.EVENTS):
            info = puzzle_view.fold(state.puzzles, env)
            if info is not None:
                _log(state, env.stamp_ns, "info", info)
        return state, ()

    @staticmethod
    def _presence(state: ConsoleState, stamp_ns: int, b: SupervisorAvailability) -> None:
        p = state.presence.setdefault(b.supervisor, Presence())
        p.state, p.reason, p.since_ns, p.said = b.state, b.reason, stamp_ns, None
        if b.supervisor == state.agent_id:
            _log(state, stamp_ns, "away" if b.state == "away" else "availability",
                 f"the agents think you are away ({b.reason}): they go on alone"
                 if b.state == "away" else
                 f"the agents think you are present ({b.reason}): they ask you again")
        else:
            _log(state, stamp_ns, "availability",
                 f"the agents think {b.supervisor} is {b.state} ({b.reason})")

    @staticmethod
    def _alive(state: ConsoleState, env: Envelope) -> None:
        b = env.body
        if isinstance(b, SessionStart):
            kinds = b.config.get("agent_kinds", {}) if isinstance(b.config, dict) else {}
            kinds = kinds if isinstance(kinds, dict) else {}
            for agent in b.agents:
                v = state.agents.setdefault(agent, AgentView())
                if v.kind == "?":
                    v.kind = str(kinds.get(agent, "?"))
            return
        v = state.agents.setdefault(env.source, AgentView())
        v.last_stamp_ns, v.last_wall_ns = env.stamp_ns, env.wall_ns
        if isinstance(b, AgentHello):
            v.kind, v.status, v.detail = b.agent_kind, "alive", ""
        elif isinstance(b, AgentHeartbeat):
            if v.status != "gone":
                v.status = "alive"
            v.detail = f"{b.inputs_consumed} in, {b.outputs_published} out" + \
                (f", {b.rejected} rejected" if b.rejected else "")
        else:
            assert isinstance(b, AgentBye)
            v.status, v.detail = "gone", f"bye: {b.reason}"

    # ------------------------------------------------------------ what the person does

    def act(self, state: ConsoleState, action: UiAction, now_ns: int
            ) -> tuple[ConsoleState, list[Event], str | None]:
        """One action of the person: the events to publish, or none and the reason."""
        if isinstance(action, Respond):
            why = self._respond_error(state, action)
            if why is not None:
                return state, [], why
            state.answered[action.request_id] = action.decision
            state.sent_ns[action.request_id] = now_ns
            state.revision += 1
            _log(state, now_ns, "you", f"{action.request_id}: {action.decision}"
                 f"{' ' + str(action.edit) if action.edit else ''}")
            edit = dict(action.edit or {})
            if "theta" in edit:
                edit = slam_view.rounded_pose(edit)
            return state, [HelpResponse(action.request_id, action.decision, state.agent_id,
                                        edit=edit)], None
        if isinstance(action, SetAvailability):
            return self._availability(state, action, now_ns)
        sv = state.slam
        if isinstance(action, Walk | Finish):
            said = slam_view.walk(sv, action) if isinstance(action, Walk) else \
                slam_view.finish(sv, state.agent_id)
            if isinstance(said, str):
                return state, [], said
            event, what = said
            state.revision += 1
            _log(state, now_ns, "you", what)
            return state, [event], None
        asked: tuple[str, InterventionBody, str] | str
        if isinstance(action, MapEdit):
            asked = slam_view.map_edit(sv, action)
        elif isinstance(action, Mapper):
            asked = slam_view.mapper(sv, {k: v.kind for k, v in state.agents.items()}, action)
        elif isinstance(action, CorrectPoseAction):
            asked = slam_view.correct(sv, action)
        else:
            assert isinstance(action, Delete)
            asked = puzzle_view.delete(state.puzzles, action)
        if isinstance(asked, str):
            return state, [], asked
        target, body, what = asked
        iv = self._intervention(state, target, body)
        if isinstance(action, MapEdit):
            slam_view.remember_edit(sv, iv.intervention_id, action)
        _log(state, now_ns, "you", f"{iv.intervention_id}: {what}")
        return state, [iv], None

    @staticmethod
    def _availability(state: ConsoleState, a: SetAvailability, now_ns: int
                      ) -> tuple[ConsoleState, list[Event], str | None]:
        """Step away or be back: the console's own word, for the coordinator."""
        p = state.presence.setdefault(state.agent_id, Presence())
        if a.state == (p.said or p.state):
            return state, [], ("you already said you are " if p.said else
                               "the agents already think you are ") + \
                f"{a.state}: nothing sent"
        p.said = a.state
        state.revision += 1
        reason = "stepped away" if a.state == "away" else "back"
        _log(state, now_ns, "you", f"availability: {reason}")
        return state, [SupervisorAvailability(state.agent_id, a.state, reason)], None

    @staticmethod
    def _intervention(state: ConsoleState, target: str, body: InterventionBody
                      ) -> Intervention:
        state.interventions += 1
        state.revision += 1
        return Intervention(f"{state.agent_id}-iv{state.interventions}", target, body,
                            state.agent_id)

    @staticmethod
    def _respond_error(state: ConsoleState, a: Respond) -> str | None:
        rid = a.request_id
        if rid in state.closed:
            return f"request {rid} was already {state.closed[rid]}: nothing sent"
        if rid in state.answered:
            return f"request {rid} was already answered ({state.answered[rid]}): nothing sent"
        offered = state.pending.get(rid)
        if offered is None:
            return f"no pending request {rid}: nothing sent"
        allowed = TASK_DECISIONS.get(offered.request.task, ("approve", "decline"))
        task = offered.request.task
        if a.decision not in allowed:
            return f"a {task} request takes {' or '.join(allowed)}, not {a.decision}"
        if a.decision == "edit":
            edit = a.edit or {}
            if task in POSE_TASKS:
                return slam_view.pose_edit_error(state.slam, task, edit)
            return puzzle_view.placement_error(task, offered.request, edit)
        return None
