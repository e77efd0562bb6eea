"""The simulated supervisor: a person who knows the ground truth (the true puzzle
layout; later the true floor plan), answers what the coordinator offers after a
latency, sometimes not at all, sometimes wrongly, and intervenes now and then from
what it sees. Everything is in simulated time and seeded, so sessions with it run
unattended and reproducibly.

The coordinator offers requests by reference: the supervisor judges the requesting
agent's own `help.request` (its payload and arrays), which it also subscribes to; an
offer whose original never arrived is rejected with an `error` event.

Behaviour (config keys, defaults):
- `latency_mean_s` (2.0) and `latency_min_s` (0.5): an answer comes
  `latency_min_s + Exp(latency_mean_s - latency_min_s)` after the offer;
- `no_response_p` (0.05): the chance of never answering an offer;
- `error_p` (0.02): the chance of a wrong judgement on a merge;
- `sa` (true): intervene unasked; `sa_interval_s` (5.0) at most one intervention per
  agent this often; `sa_max_pieces` (8) pieces deleted at most per intervention;
  `sa_max_interventions` (40) per agent in all (a person gives up at some point);
- `trim` (true): judge the trim frame (false: approve whatever is proposed);
- `place` (false; new sessions turn it on): a wrong merge of a single piece is
  answered with where the piece goes (`edit` `{y, x, turns}` in the request's layout)
  when its right cell, as the rest of the cluster stands, is free and next to the
  cluster; else declined. `place_extra_s` (2.0): the extra time finding the cell takes;
- `sa_review` (true, with `sa`): when shown the assembly for the trim frame, delete the
  pieces misplaced inside the image first (the agent reconnects them and asks again);
- `away` (none): an availability model, `{"every_s": E, "for_s": F, "until_s": U}`: the
  person leaves the desk now and then, on average every `E` simulated seconds for `F`
  seconds (exponential gaps and durations, drawn at the start from the agent's seed, in
  their own stream, up to `U`, default 3600), or `{"spans": [[t0, t1], ...]}` at given
  times. Away, they answer nothing and intervene nowhere; what was offered meanwhile is
  answered after they are back. When the coordinator takes them to be away (a
  `supervisor.availability` of theirs) while they are there, or once they are back
  after it did, they say they are there, as a person who notices that the agents went on
  alone would.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bus_schema import Envelope, Event, key_expr
from bus_schema.events import (
    COORDINATOR,
    Error,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
    OriginalRequests,
    SupervisorAvailability,
    TimerFired,
    TimerSet,
    rejection,
)
from bus_schema.interventions import DeletePieces
from bus_schema.puzzle import PuzzleClusters, PuzzleTask, PuzzleTruth
from bus_schema.tasks import MERGE_APPROVAL, TRIM_APPROVAL

from .puzzle_judge import Truth


@dataclass
class Planned:
    response: HelpResponse


def request_to_judge(originals: OriginalRequests, counts: Counter[str], env: Envelope
                     ) -> HelpRequest | tuple[Event, ...]:
    """For a `help.request` envelope: the original to judge when it is the coordinator's
    offer; else what to publish instead: nothing for an agent's own request (kept for
    its offer), the `error` for an offer whose original never came (counted)."""
    got = originals.receive(env)
    if got is None:
        return ()
    if isinstance(got, Error):
        counts["missing_original"] += 1
        return (got,)
    return got


def truth_error(truth: PuzzleTruth, pieces: Any) -> str | None:
    """Why `truth` cannot be the truth of a puzzle (of `pieces`, when known), or None:
    `origin` a permutation of the rows x cols pieces, `turns` one of 0..3 each."""
    n = len(truth.origin)
    if truth.rows <= 0 or truth.cols <= 0 or truth.rows * truth.cols != n:
        return f"{n} pieces are not {truth.rows} x {truth.cols}"
    if len(truth.turns) != n or (n and not 0 <= int(truth.turns.min()) <= 3) or \
            (n and int(truth.turns.max()) > 3):
        return f"turns must be {n} quarter turns 0..3"
    if not np.array_equal(np.sort(truth.origin), np.arange(n)):
        return f"origin is not a permutation of the {n} pieces"
    if pieces is not None and len(pieces) != n:
        return f"{n} pieces in the truth, {len(pieces)} in the task"
    return None


@dataclass
class SimSupervisorState:
    agent_id: str
    rng: np.random.Generator
    latency_mean_ns: float
    latency_min_ns: int
    no_response_p: float
    error_p: float
    sa: bool
    sa_interval_ns: int
    sa_max_pieces: int
    sa_max_interventions: int
    judge_trim: bool
    sa_review: bool = True
    place: bool = False
    place_extra_ns: int = 0
    truths: dict[str, Truth] = field(default_factory=dict)
    pieces: dict[str, Any] = field(default_factory=dict)
    planned: dict[str, Planned] = field(default_factory=dict)
    originals: OriginalRequests = field(default_factory=OriginalRequests)
    """The agents' own requests not yet offered; a `rerequest` one is kept (it may be
    offered again and this supervisor does not hear when its answer closes it)."""
    next_sa_ns: dict[str, int] = field(default_factory=dict)
    sa_done: Counter[str] = field(default_factory=Counter)
    interventions: int = 0
    counts: Counter[str] = field(default_factory=Counter)
    away_spans: tuple[tuple[int, int], ...] = ()
    """When the person is away from the desk (simulated ns, [start, end))."""
    thought_away: bool = False
    """The coordinator's last word on this supervisor: taken to be away."""


def away_spans(config: Any, seed: int) -> tuple[tuple[int, int], ...]:
    """The `away` config as sorted spans of simulated ns (see the module docstring)."""
    if config is None:
        return ()
    if not isinstance(config, Mapping):
        raise ValueError("away must be {every_s, for_s[, until_s]} or {spans: [[t0, t1]...]}")
    if "spans" in config:
        spans = []
        for span in config["spans"]:
            t0, t1 = (float(v) for v in span)
            if not 0 <= t0 < t1:
                raise ValueError(f"away span {span!r} must have 0 <= start < end")
            spans.append((int(t0 * 1e9), int(t1 * 1e9)))
        return _merged(spans)
    every, length = float(config["every_s"]), float(config["for_s"])
    until = float(config.get("until_s", 3600.0))
    if not (every > 0 and length > 0 and until > 0):
        raise ValueError("away: every_s, for_s and until_s must be > 0")
    # Its own stream: the answers and judgements draw exactly as without the model.
    rng = np.random.default_rng([seed, 0x617761])
    out: list[tuple[int, int]] = []
    t = 0.0
    while True:
        t += float(rng.exponential(every))
        if t >= until:
            return tuple(out)
        end = t + float(rng.exponential(length))
        out.append((int(t * 1e9), int(end * 1e9)))
        t = end


def _merged(spans: Sequence[tuple[int, int]]) -> tuple[tuple[int, int], ...]:
    """Overlapping or touching spans as one: an absence ends when the last one does."""
    out: list[tuple[int, int]] = []
    for t0, t1 in sorted(spans):
        if out and t0 <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], t1))
        else:
            out.append((t0, t1))
    return tuple(out)


def away_until(spans: Sequence[tuple[int, int]], t_ns: int) -> int | None:
    """The end of the absence `t_ns` falls in, or None when the person is there."""
    for t0, t1 in spans:
        if t0 <= t_ns < t1:
            return t1
    return None


class SimSupervisor:
    kind = "sim-supervisor"
    wants_clock = False

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> SimSupervisorState:
        mean = float(config.get("latency_mean_s", 2.0))
        low = float(config.get("latency_min_s", 0.5))
        return SimSupervisorState(
            agent_id=agent_id, rng=np.random.default_rng(seed),
            latency_mean_ns=max(mean - low, 0.0) * 1e9, latency_min_ns=int(low * 1e9),
            no_response_p=float(config.get("no_response_p", 0.05)),
            error_p=float(config.get("error_p", 0.02)), sa=bool(config.get("sa", True)),
            sa_interval_ns=int(float(config.get("sa_interval_s", 5.0)) * 1e9),
            sa_max_pieces=int(config.get("sa_max_pieces", 8)),
            sa_max_interventions=int(config.get("sa_max_interventions", 40)),
            judge_trim=bool(config.get("trim", True)),
            sa_review=bool(config.get("sa_review", True)),
            place=bool(config.get("place", False)),
            place_extra_ns=int(float(config.get("place_extra_s", 2.0)) * 1e9),
            away_spans=away_spans(config.get("away"), seed),
        )

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return (
            # The coordinator's offers and the agents' own requests (their arrays).
            key_expr(session, "*", HelpRequest.STREAM),
            key_expr(session, COORDINATOR, HelpTimeout.STREAM),
            key_expr(session, COORDINATOR, SupervisorAvailability.STREAM),
            key_expr(session, "*", PuzzleTruth.STREAM),
            key_expr(session, "*", PuzzleTask.STREAM),
            key_expr(session, "*", PuzzleClusters.STREAM),
        )

    def digest(self, state: SimSupervisorState) -> str:
        parts: tuple[Any, ...] = (sorted(state.planned), sorted(state.originals.requests),
                                  state.interventions, sorted(state.counts.items()),
                                  state.rng.bit_generator.state["state"])
        if state.away_spans:
            parts += (state.thought_away,)
        text = repr(parts)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def step(self, state: SimSupervisorState, env: Envelope
             ) -> tuple[SimSupervisorState, Sequence[Event]]:
        b = env.body
        if isinstance(b, PuzzleTask):
            state.pieces[b.target] = b.pieces
            return state, ()
        if isinstance(b, PuzzleTruth):
            # A person sees pixels: with the pieces, look-alike pieces are interchangeable.
            pieces = state.pieces.get(b.target)
            why = truth_error(b, pieces)
            if why is not None:
                return state, (rejection(env, f"puzzle truth for {b.target!r}: {why}"),)
            state.truths[b.target] = (
                Truth.with_pieces(b.rows, b.cols, b.origin, b.turns, pieces)
                if pieces is not None else Truth(b.rows, b.cols, b.origin, b.turns))
            return state, ()
        if isinstance(b, HelpRequest):
            got = request_to_judge(state.originals, state.counts, env)
            return state, (self._offered(state, env, got) if isinstance(got, HelpRequest)
                           else got)
        if isinstance(b, HelpTimeout):
            if b.outcome != "rerequest":
                state.planned.pop(b.request_id, None)
                state.originals.forget(b.request_id)
            return state, ()
        if isinstance(b, TimerFired) and b.timer_id.startswith("answer:"):
            planned = state.planned.pop(b.timer_id[len("answer:"):], None)
            return state, ([planned.response] if planned else [])
        if isinstance(b, SupervisorAvailability) and b.supervisor == state.agent_id:
            return state, self._availability(state, env, b)
        if isinstance(b, TimerFired) and b.timer_id == "back":
            if not state.thought_away:
                return state, ()
            state.thought_away = False
            state.counts["said_back"] += 1
            return state, [SupervisorAvailability(state.agent_id, "present", "back")]
        if isinstance(b, PuzzleClusters):
            return state, self._look(state, env, b)
        return state, ()

    # ------------------------------------------------------------ SC: answering

    def _availability(self, state: SimSupervisorState, env: Envelope,
                      said: SupervisorAvailability) -> list[Event]:
        """The coordinator's estimate of this supervisor: taken to be away, the person
        says they are there as soon as they are (after their shortest latency)."""
        state.thought_away = said.state == "away"
        if not state.thought_away:
            return []
        back = away_until(state.away_spans, env.stamp_ns) or env.stamp_ns
        return [TimerSet("back", back + state.latency_min_ns, "back")]

    def _offered(self, state: SimSupervisorState, env: Envelope, req: HelpRequest
                 ) -> list[Event]:
        if req.request_id in state.planned:
            return []  # offered again (re-request): the answer is already on its way
        if state.rng.random() < state.no_response_p:
            state.counts["ignored"] += 1
            return []
        response = self._judge(state, req)
        if response is None:
            return []
        # Away from the desk, the person sees the offer when they are back (and then
        # answers it without the review of a person who watched it come).
        seen_ns = away_until(state.away_spans, env.stamp_ns) or env.stamp_ns
        if seen_ns != env.stamp_ns:
            state.counts["seen_late"] += 1
        review = self._review(state, req) if seen_ns == env.stamp_ns else []
        latency = state.latency_min_ns + int(state.rng.exponential(state.latency_mean_ns)) \
            if state.latency_mean_ns > 0 else state.latency_min_ns
        if response.decision == "edit" and req.task == MERGE_APPROVAL:
            latency += state.place_extra_ns  # finding the cell takes longer than a click
        state.planned[req.request_id] = Planned(response)
        return [*review, TimerSet(f"answer:{req.request_id}", seen_ns + latency, "answer")]

    def _review(self, state: SimSupervisorState, req: HelpRequest) -> list[Event]:
        """Shown the whole assembly for the trim frame, the supervisor also deletes the
        pieces it sees misplaced inside the image (those outside are trimmed and refilled
        anyway). SA at the last moment before trimming: it counts towards
        `sa_max_interventions` but is not held to `sa_interval_s`, the agent asked for
        a look."""
        truth = state.truths.get(req.requester)
        if not state.sa or not state.sa_review or truth is None or \
                req.task != TRIM_APPROVAL or \
                state.sa_done[req.requester] >= state.sa_max_interventions:
            return []
        layout = req.arrays["layout"]
        frame = truth.best_frame(layout)
        h, w = (truth.rows, truth.cols) if frame["turns"] == 0 else (truth.cols, truth.rows)
        inside = {int(p) for p, y, x, _ in layout.tolist()
                  if frame["y"] <= y < frame["y"] + h and frame["x"] <= x < frame["x"] + w}
        # Pieces outside the true frame are trimmed and refilled anyway.
        wrong = [p for p in truth.misplaced(layout) if p in inside]
        if not wrong:
            return []
        state.interventions += 1
        state.sa_done[req.requester] += 1
        return [Intervention(
            intervention_id=f"{state.agent_id}-iv{state.interventions}", target=req.requester,
            body=DeletePieces(int(req.payload["cluster"]), tuple(wrong[: state.sa_max_pieces])),
            responder=state.agent_id)]

    def _judge(self, state: SimSupervisorState, req: HelpRequest) -> HelpResponse | None:
        truth = state.truths.get(req.requester)
        if req.task == MERGE_APPROVAL and truth is not None:
            a, b = req.payload["pieces"]
            part = req.arrays.get("part")
            ok = truth.merge_correct(req.arrays["layout"], part) if part is not None \
                else truth.pair_correct(req.arrays["layout"], int(a), int(b))
            right = ok
            if state.rng.random() < state.error_p:
                ok = not ok
                state.counts["misjudged"] += 1
            if not ok and not right and state.place and part is not None:
                cell = truth.place_single(req.arrays["layout"], part)
                if cell is not None:
                    state.counts["place"] += 1
                    return HelpResponse(req.request_id, "edit", state.agent_id, edit=cell)
            state.counts["approve" if ok else "decline"] += 1
            return HelpResponse(req.request_id, "approve" if ok else "decline", state.agent_id)
        if req.task == TRIM_APPROVAL and truth is not None and state.judge_trim:
            best = truth.best_frame(req.arrays["layout"])
            proposed = req.payload["frame"]
            same = (proposed["y"], proposed["x"], proposed["turns"] % 2) == \
                (best["y"], best["x"], best["turns"])
            state.counts["trim_approve" if same else "trim_edit"] += 1
            return HelpResponse(req.request_id, "approve" if same else "edit", state.agent_id,
                                edit={} if same else best)
        state.counts["approve_unjudged"] += 1
        return HelpResponse(req.request_id, "approve", state.agent_id)

    # ------------------------------------------------------------ SA: looking

    def _look(self, state: SimSupervisorState, env: Envelope, snap: PuzzleClusters
              ) -> list[Event]:
        truth = state.truths.get(env.source)
        if not state.sa or truth is None or snap.phase not in ("assembling", "awaiting_merge"):
            return []
        if away_until(state.away_spans, env.stamp_ns) is not None:
            return []  # away from the desk: nobody looks
        if env.stamp_ns < state.next_sa_ns.get(env.source, 0) or \
                state.sa_done[env.source] >= state.sa_max_interventions:
            return []
        layout = snap.layout
        for cid in np.unique(layout[:, 0]).tolist():
            rows = layout[layout[:, 0] == cid][:, 1:]
            wrong = truth.misplaced(rows)
            if wrong:
                state.next_sa_ns[env.source] = env.stamp_ns + state.sa_interval_ns
                state.interventions += 1
                state.sa_done[env.source] += 1
                return [Intervention(
                    intervention_id=f"{state.agent_id}-iv{state.interventions}",
                    target=env.source,
                    body=DeletePieces(int(cid), tuple(wrong[: state.sa_max_pieces])),
                    responder=state.agent_id)]
        return []
