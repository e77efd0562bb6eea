"""The console supervisor as a reducer: the same events in and out as the simulated
supervisor, but the decisions come from a person.

`step` consumes what the coordinator offers and tells (help requests, time-outs, routed
responses and interventions, its errors) and what the puzzle agents show (tasks,
clusters); `act` turns one action of the person (`protocol.UiAction`) into at most one
bus event, or into a reason why not. Both are pure: no clock, no I/O. The web server
(`server.py`) calls `act` on the shell thread and publishes its outputs through the
agent's output port, so the recording holds the person's decisions as this agent's
outputs (see docs/console.md on replay).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bus_schema import Envelope, Event, key_expr
from bus_schema.events import Error, HelpRequest, HelpResponse, HelpTimeout, Intervention
from bus_schema.interventions import DeletePieces
from bus_schema.puzzle import PuzzleClusters, PuzzleSolved, PuzzleTask

from .protocol import Delete, Respond, UiAction

COORDINATOR = "coordinator"
LOG_LIMIT = 500
TASK_DECISIONS = {"merge_approval": ("approve", "decline"),
                  "trim_approval": ("approve", "edit")}


@dataclass
class Offered:
    request: HelpRequest
    offered_ns: int
    deadline_ns: int
    """When the coordinator applies the no-response strategy (-1: never)."""


@dataclass
class PuzzleView:
    target: str
    name: str
    pieces: np.ndarray[Any, Any]
    rows: int
    cols: int
    phase: str = "waiting"
    merges: int = 0
    completion: float = 0.0
    layout: np.ndarray[Any, Any] | None = None
    stamp_ns: int = 0


@dataclass
class ConsoleState:
    agent_id: str
    arrived: dict[str, int] = field(default_factory=dict)
    pending: dict[str, Offered] = field(default_factory=dict)
    answered: dict[str, str] = field(default_factory=dict)
    """Decisions sent and not yet confirmed by the coordinator."""
    closed: dict[str, str] = field(default_factory=dict)
    puzzles: dict[str, PuzzleView] = field(default_factory=dict)
    log: list[dict[str, Any]] = field(default_factory=list)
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
            key_expr(session, COORDINATOR, HelpResponse.STREAM),
            key_expr(session, COORDINATOR, HelpTimeout.STREAM),
            key_expr(session, COORDINATOR, Intervention.STREAM),
            key_expr(session, "*", Error.STREAM),
            key_expr(session, "*", PuzzleTask.STREAM),
            key_expr(session, "*", PuzzleClusters.STREAM),
            key_expr(session, "*", PuzzleSolved.STREAM),
        )

    def digest(self, state: ConsoleState) -> str:
        text = repr((sorted(state.pending), sorted(state.closed.items()),
                     sorted(state.answered.items()), state.interventions, len(state.log)))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    # ------------------------------------------------------------ what the bus says

    def step(self, state: ConsoleState, env: Envelope) -> tuple[ConsoleState, Sequence[Event]]:
        b = env.body
        state.revision += 1
        if isinstance(b, HelpRequest):
            if env.source != COORDINATOR:
                state.arrived.setdefault(b.request_id, env.stamp_ns)
            elif b.request_id not in state.closed:
                start = state.arrived.get(b.request_id, env.stamp_ns)
                again = b.request_id in state.pending
                state.pending[b.request_id] = Offered(
                    b, env.stamp_ns, start + b.timeout_ns if b.timeout_ns > 0 else -1)
                _log(state, env.stamp_ns, "request",
                     f"{'re-offered' if again else 'offered'}: {b.request_id} ({b.task} from "
                     f"{b.requester}, SC {b.sc_value:.2f} < {b.sc_threshold:.2f})"
                     if b.task == "merge_approval" else
                     f"offered: {b.request_id} ({b.task} from {b.requester})")
        elif isinstance(b, HelpResponse) and env.source == COORDINATOR:
            state.pending.pop(b.request_id, None)
            state.answered.pop(b.request_id, None)
            state.closed[b.request_id] = f"answered {b.decision} by {b.responder}"
            _log(state, env.stamp_ns, "response",
                 f"{b.request_id}: {b.decision} by {b.responder} (routed)")
        elif isinstance(b, HelpTimeout) and env.source == COORDINATOR:
            offered = state.pending.get(b.request_id)
            if b.outcome == "rerequest" and offered is not None:
                offered.deadline_ns = env.stamp_ns + offered.request.timeout_ns
            else:
                state.pending.pop(b.request_id, None)
                state.answered.pop(b.request_id, None)
                state.closed[b.request_id] = f"timed out ({b.strategy}: {b.outcome})"
            _log(state, env.stamp_ns, "timeout",
                 f"{b.request_id}: no response, {b.strategy} -> {b.outcome}")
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
        elif isinstance(b, PuzzleTask):
            state.puzzles[b.target] = PuzzleView(b.target, b.name, b.pieces, b.rows, b.cols)
        elif isinstance(b, PuzzleClusters):
            view = state.puzzles.get(env.source)
            if view is not None:
                view.phase, view.merges, view.completion = b.phase, b.merges, b.completion
                view.layout, view.stamp_ns = b.layout, env.stamp_ns
        elif isinstance(b, PuzzleSolved):
            view = state.puzzles.get(env.source)
            if view is not None:
                view.phase = "solved"
                _log(state, env.stamp_ns, "info",
                     f"{env.source} solved ({b.merges} merges, {b.requests} requests)")
        return state, ()

    # ------------------------------------------------------------ what the person does

    def act(self, state: ConsoleState, action: UiAction, now_ns: int
            ) -> tuple[ConsoleState, list[Event], str | None]:
        """One action of the person: the events to publish, or none and the reason."""
        if isinstance(action, Respond):
            why = self._respond_error(state, action)
            if why is not None:
                return state, [], why
            state.answered[action.request_id] = action.decision
            state.revision += 1
            _log(state, now_ns, "you", f"{action.request_id}: {action.decision}"
                 f"{' ' + str(action.edit) if action.edit else ''}")
            return state, [HelpResponse(action.request_id, action.decision, state.agent_id,
                                        edit=dict(action.edit or {}))], None
        assert isinstance(action, Delete)
        why = self._delete_error(state, action)
        if why is not None:
            return state, [], why
        state.interventions += 1
        state.revision += 1
        iid = f"{state.agent_id}-iv{state.interventions}"
        _log(state, now_ns, "you", f"{iid}: delete pieces {list(action.pieces)} of cluster "
             f"{action.cluster} of {action.target}")
        return state, [Intervention(iid, action.target,
                                    DeletePieces(action.cluster, action.pieces),
                                    state.agent_id)], None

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
        if a.decision not in allowed:
            return f"a {offered.request.task} request takes {' or '.join(allowed)}, " \
                f"not {a.decision}"
        return None

    @staticmethod
    def _delete_error(state: ConsoleState, a: Delete) -> str | None:
        view = state.puzzles.get(a.target)
        if view is None or view.layout is None:
            return f"no puzzle {a.target!r} with clusters to delete from"
        if view.phase not in ("assembling", "awaiting_merge"):
            return f"{a.target} takes no deletions while {view.phase.replace('_', ' ')}"
        layout = view.layout
        members = set(layout[layout[:, 0] == a.cluster][:, 1].tolist())
        if not members:
            return f"{a.target} has no cluster {a.cluster}"
        outside = sorted(set(a.pieces) - members)
        if outside:
            return f"pieces {outside} are not in cluster {a.cluster} of {a.target}"
        return None
