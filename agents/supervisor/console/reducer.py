"""The console supervisor as a reducer: the same events in and out as the simulated
supervisor, but the decisions come from a person.

`step` consumes what the coordinator offers and tells (help requests, time-outs, routed
responses and interventions, its errors), what the puzzle agents show (tasks,
clusters), what the SLAM agents show (the global map's deltas, the robot's estimate,
where the headset is), who is alive (hellos, heartbeats, byes) and whether the
coordinator thinks the supervisors are there (`supervisor.availability`); `act` turns one
action of the person (`protocol.UiAction`) into at most one bus event, or into a
reason why not. Both are pure: no clock, no I/O. The web server
(`server.py`) calls `act` on the shell thread and publishes its outputs through the
agent's output port, so the recording holds the person's decisions as this agent's
outputs (see docs/console.md on replay).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.grid.deltas import apply_delta
from agents.grid.edits import edit_cells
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
from bus_schema.interventions import (
    CorrectPose,
    DeletePieces,
    DrawLine,
    FreeRegion,
    HeadsetMapper,
    SetCells,
)
from bus_schema.puzzle import PuzzleClusters, PuzzleSolved, PuzzleTask
from bus_schema.slam import SlamFinished, SlamMapDelta, SlamPose, SlamTruth, SlamWalk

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


def single_part(r: HelpRequest) -> int | None:
    """The side (0 or 1) of a merge's temporary cluster that is its only single piece (the
    piece the merge moves), if there is one."""
    part, layout = r.arrays.get("part"), r.arrays.get("layout")
    if part is None or layout is None or len(part) != len(layout):
        return None
    sizes = [int(np.sum(np.asarray(part) == side)) for side in (0, 1)]
    return sizes.index(1) if sorted(sizes)[:1] == [1] and sizes != [1, 1] else None


LOG_LIMIT = 500
TASK_DECISIONS = {"merge_approval": ("approve", "decline", "edit"),
                  "trim_approval": ("approve", "edit"),
                  "pose_estimation": ("approve", "edit"),
                  "hmd_relocalize": ("approve", "edit"),
                  "map_area": ("approve", "decline")}
POSE_TASKS = ("pose_estimation", "hmd_relocalize")
EDITS_SHOWN = 200
HEADSET_KIND = "arhmd"
PARTICLES_SHOWN = 500
"""At most this many of the robot's particles go to the page (evenly picked)."""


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


@dataclass(frozen=True)
class MapGeometry:
    x0: float
    y0: float
    delta: float
    rows: int
    cols: int

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x < self.x0 + self.cols * self.delta and \
            self.y0 <= y < self.y0 + self.rows * self.delta


@dataclass
class SlamView:
    """The SLAM part of what the console has seen: the global map (from the
    coordinator's deltas), the robot's latest estimate, where the headset is, and the
    map edits this console made (drawn as a layer)."""

    geometry: MapGeometry | None = None
    grid: np.ndarray[Any, Any] | None = None
    map_seq: int = -1
    robot: str = ""
    pose: dict[str, Any] | None = None
    headset: tuple[float, float, float] | None = None
    seen_robot: tuple[float, float, float] | None = None
    """Where the robot really is (`slam.truth`): what a person in the room sees."""
    edits: list[dict[str, Any]] = field(default_factory=list)
    mapper_on: bool | None = None
    finished: bool = False
    """The person said their part is done (`slam.finished`)."""
    walk: list[list[float]] = field(default_factory=list)
    """The last route this console sent (`slam.walk`)."""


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


def _particles(p: np.ndarray[Any, Any]) -> list[list[float]]:
    """The particles for the page: [x, y] to the millimetre and theta to 0.01 rad."""
    arr = np.asarray(p, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or not len(arr):
        return []
    if len(arr) > PARTICLES_SHOWN:
        arr = arr[np.linspace(0, len(arr) - 1, PARTICLES_SHOWN).astype(np.int64)]
    out = np.round(arr, 3)
    out[:, 2] = np.round(arr[:, 2], 2)
    return out.tolist()  # type: ignore[no-any-return]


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
            key_expr(session, "*", PuzzleTask.STREAM),
            key_expr(session, "*", PuzzleClusters.STREAM),
            key_expr(session, "*", PuzzleSolved.STREAM),
            key_expr(session, COORDINATOR, SlamMapDelta.STREAM),
            key_expr(session, "*", SlamPose.STREAM),
            key_expr(session, "*", SlamTruth.STREAM),
            key_expr(session, "*", SlamFinished.STREAM),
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
             if b.task == "merge_approval" else
             f"offered: {b.request_id} ({b.task} from {b.requester})")

    def step(self, state: ConsoleState, env: Envelope) -> tuple[ConsoleState, Sequence[Event]]:
        b = env.body
        if isinstance(b, AgentHello | AgentHeartbeat | AgentBye | SessionStart):
            self._alive(state, env)
            return state, ()
        state.revision += 1
        if isinstance(b, SlamMapDelta | SlamPose | SlamTruth | SlamFinished):
            self._slam(state, env)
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

    @staticmethod
    def _slam(state: ConsoleState, env: Envelope) -> None:
        b, sv = env.body, state.slam
        if isinstance(b, SlamMapDelta):
            if b.layer != "global" or env.source != COORDINATOR:
                return
            try:
                grid = apply_delta(sv.grid, b.keyframe, b.rows, b.cols, b.index, b.values)
            except ValueError as exc:
                _log(state, env.stamp_ns, "error", f"global map delta {b.seq}: {exc}")
                return
            sv.grid, sv.map_seq = grid, b.seq
            sv.geometry = MapGeometry(b.x0, b.y0, b.delta, b.rows, b.cols)
        elif isinstance(b, SlamPose):
            sv.robot = env.source
            cov = np.asarray(b.covariance, dtype=np.float64)
            sv.pose = {"scan": b.scan, "pose": [round(float(v), 4) for v in b.pose],
                       "mean": [round(float(v), 4) for v in b.mean],
                       "cov_xy": [round(float(v), 6) for v in
                                  (cov[0, 0], cov[0, 1], cov[1, 1])]
                       if cov.shape[0] >= 2 and cov.shape[1] >= 2 else [0.0, 0.0, 0.0],
                       "n_eff": round(b.n_eff, 3), "corrected": b.corrected,
                       "particles": _particles(b.particles),
                       "t": round(env.stamp_ns / 1e9, 2)}
            if b.corrected:
                _log(state, env.stamp_ns, "info", f"{env.source} pose corrected: "
                     f"({b.pose[0]:.2f}, {b.pose[1]:.2f}, {math.degrees(b.pose[2]):.0f} deg)")
        elif isinstance(b, SlamTruth):
            sv.headset = tuple(round(float(v), 4) for v in b.headset)  # type: ignore[assignment]
            sv.seen_robot = tuple(round(float(v), 4) for v in b.robot)  # type: ignore[assignment]
        elif isinstance(b, SlamFinished):
            _log(state, env.stamp_ns, "info", f"{env.source} finished: {b.reached} goals "
                 f"reached, {b.unreachable} unreachable{' ' + b.detail if b.detail else ''}")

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
            if "theta" in edit:  # a pose: the heading in (-pi, pi]
                edit = {"x": round(edit["x"], 4), "y": round(edit["y"], 4),
                        "theta": round(math.remainder(edit["theta"], 2 * math.pi), 5)}
            return state, [HelpResponse(action.request_id, action.decision, state.agent_id,
                                        edit=edit)], None
        if isinstance(action, MapEdit):
            return self._map_edit(state, action, now_ns)
        if isinstance(action, Mapper):
            return self._mapper(state, action, now_ns)
        if isinstance(action, Walk):
            g = state.slam.geometry
            if g is None:
                return state, [], "no global map yet: nowhere to walk"
            off = [p for p in action.route if not g.contains(*p)]
            if off:
                return state, [], f"waypoint ({off[0][0]:.2f}, {off[0][1]:.2f}) is off the " \
                    "map: nothing sent"
            state.slam.walk = [[round(x, 3), round(y, 3)] for x, y in action.route]
            state.revision += 1
            _log(state, now_ns, "you", f"walk: {len(action.route)} waypoint"
                 f"{'s' * (len(action.route) != 1)} to ({action.route[-1][0]:.2f}, "
                 f"{action.route[-1][1]:.2f})")
            return state, [SlamWalk(np.asarray(state.slam.walk, dtype=np.float64))], None
        if isinstance(action, CorrectPoseAction):
            return self._correct(state, action, now_ns)
        if isinstance(action, SetAvailability):
            return self._availability(state, action, now_ns)
        if isinstance(action, Finish):
            sv = state.slam
            if sv.geometry is None and sv.pose is None:
                return state, [], "no SLAM session here: nothing to finish"
            if sv.finished:
                return state, [], "you already said you are done: nothing sent"
            sv.finished = True
            state.revision += 1
            _log(state, now_ns, "you", "done: slam.finished")
            return state, [SlamFinished(detail=f"{state.agent_id}: the person at the console "
                                        "is done")], None
        assert isinstance(action, Delete)
        why = self._delete_error(state, action)
        if why is not None:
            return state, [], why
        iv = self._intervention(state, action.target,
                                DeletePieces(action.cluster, action.pieces))
        _log(state, now_ns, "you", f"{iv.intervention_id}: delete pieces "
             f"{list(action.pieces)} of cluster {action.cluster} of {action.target}")
        return state, [iv], None

    def _map_edit(self, state: ConsoleState, a: MapEdit, now_ns: int
                  ) -> tuple[ConsoleState, list[Event], str | None]:
        g = state.slam.geometry
        if g is None:
            return state, [], "no global map yet: nothing to edit"
        body: SetCells | DrawLine | FreeRegion
        if a.edit == "cells":
            body = SetCells(np.array(a.cells, dtype=np.int32).reshape(-1, 2), a.occupied)
            what = f"{len(a.cells)} cell{'s' * (len(a.cells) != 1)} " \
                f"{'occupied' if a.occupied else 'free'}"
        elif a.edit == "line":
            body = DrawLine(a.r0, a.c0, a.r1, a.c1)
            what = f"line of occupied cells ({a.r0}, {a.c0}) to ({a.r1}, {a.c1})"
        else:
            body = FreeRegion(a.r0, a.c0, a.r1, a.c1)
            what = f"free rows {a.r0}..{a.r1}, cols {a.c0}..{a.c1}"
        cells = edit_cells(body, g.rows, g.cols)
        if isinstance(cells, str):
            return state, [], f"map edit not sent: {cells}"
        iv = self._intervention(state, COORDINATOR, body)
        shown: dict[str, Any] = {"id": iv.intervention_id, "edit": a.edit}
        if a.edit == "cells":
            shown.update(cells=[list(c) for c in a.cells], occupied=a.occupied)
        else:
            shown.update(r0=a.r0, c0=a.c0, r1=a.r1, c1=a.c1)
        state.slam.edits.append(shown)
        del state.slam.edits[:-EDITS_SHOWN]
        _log(state, now_ns, "you", f"{iv.intervention_id}: {what}")
        return state, [iv], None

    def _mapper(self, state: ConsoleState, a: Mapper, now_ns: int
                ) -> tuple[ConsoleState, list[Event], str | None]:
        headsets = sorted(k for k, v in state.agents.items() if v.kind == HEADSET_KIND)
        if not headsets:
            return state, [], "no headset in this session: nothing sent"
        iv = self._intervention(state, headsets[0], HeadsetMapper(a.on))
        state.slam.mapper_on = a.on
        _log(state, now_ns, "you", f"{iv.intervention_id}: {headsets[0]} map builder "
             f"{'on' if a.on else 'off'}")
        return state, [iv], None

    def _correct(self, state: ConsoleState, a: CorrectPoseAction, now_ns: int
                 ) -> tuple[ConsoleState, list[Event], str | None]:
        sv, g = state.slam, state.slam.geometry
        if not sv.robot or g is None:
            return state, [], "no robot estimate and map yet: nothing to correct"
        if not g.contains(a.x, a.y):
            return state, [], f"the pose ({a.x:.2f}, {a.y:.2f}) is off the map: nothing sent"
        body = CorrectPose(round(a.x, 4), round(a.y, 4),
                           round(math.remainder(a.theta, 2 * math.pi), 5))
        iv = self._intervention(state, sv.robot, body)
        _log(state, now_ns, "you", f"{iv.intervention_id}: {sv.robot} pose corrected unasked "
             f"to ({body.x:.2f}, {body.y:.2f}, {math.degrees(body.theta):.0f} deg)")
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
    def _intervention(state: ConsoleState, target: str, body: Any) -> Intervention:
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
                if "theta" not in edit:
                    return f"a {task} edit is a pose {{x, y, theta}}, not {edit}"
                g = state.slam.geometry
                if g is not None and not g.contains(edit["x"], edit["y"]):
                    return f"the pose ({edit['x']:.2f}, {edit['y']:.2f}) is off the map " \
                        f"(x {g.x0:.2f}..{g.x0 + g.cols * g.delta:.2f}, y {g.y0:.2f}.." \
                        f"{g.y0 + g.rows * g.delta:.2f}): nothing sent"
            elif "turns" not in edit:
                what = "cell" if task == "merge_approval" else "frame"
                return f"a {task} edit is a {what} {{y, x, turns}}, not {edit}"
            elif task == "merge_approval" and single_part(offered.request) is None:
                return "only a merge of a single piece can be placed elsewhere: nothing sent"
        return None

    @staticmethod
    def _delete_error(state: ConsoleState, a: Delete) -> str | None:
        view = state.puzzles.get(a.target)
        if view is None or view.layout is None:
            return f"no puzzle {a.target!r} with clusters to delete from"
        # The agent queues a deletion that arrives while it waits for an answer and
        # applies it after the answer (then it proposes the trim frame again).
        if view.phase not in ("assembling", "awaiting_merge", "awaiting_trim"):
            return f"{a.target} takes no deletions while {view.phase.replace('_', ' ')}"
        layout = view.layout
        members = set(layout[layout[:, 0] == a.cluster][:, 1].tolist())
        if not members:
            return f"{a.target} has no cluster {a.cluster}"
        outside = sorted(set(a.pieces) - members)
        if outside:
            return f"pieces {outside} are not in cluster {a.cluster} of {a.target}"
        return None
