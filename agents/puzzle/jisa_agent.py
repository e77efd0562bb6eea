"""The puzzle agent as a JISA reducer (paper: "JISA in Automated Puzzle Reconstruction").

Theory of operation. A `puzzle.task` brings the shuffled pieces; the agent computes the
MGC compatibilities and runs the tree-based reconstruction one proposal at a time. In
`sc` and `jisa` modes, a merge whose either piece has a GLCM entropy below the
threshold, and whose match is not sure (normalised MGC at least `sure_score`), is not
committed: the agent publishes a `help.request` (task `merge_approval`) with the
temporary cluster, which of its two parts each piece comes from, the two responsible
pieces and their location in it, and waits. Approve commits the merge, decline
rejects it (its edge is deleted for good); for a merge of a single piece, `edit` with
`{y, x, turns}` (a cell of the request's layout) rejects the proposed edge and joins the
piece at that cell instead (`TreeReconstruction.place`; a cell the cluster cannot take
is taken as a decline, with an `error`); no answer within the time-out proceeds with
the merge, which the coordinator signals with a `help.timeout` whose outcome is the
default decision. The agent learns from declines: a single piece (or a pixel-identical
one) declined `learn_after` times in the same place next to the same piece is not
proposed there again.

The asking rule (when to ask) is agents/puzzle/asking.py. Two of them (config
`sc_policy`): `entropy`, the paper's (above; the default, so a config without the key
behaves as before), and `expected_cost` (agents/puzzle/confidence.py): the agent
predicts the probability `p_err` that the merge is wrong from the compatibilities and
the reconstruction state and asks iff `p_err * damage > ask_cost`, damage being the
pieces of the smaller cluster and `ask_cost` the price of a request in misplaced
pieces. Its requests carry `sc_metric` "p_error", `sc_value` p_err and `sc_threshold`
the break-even probability `ask_cost / damage`.

Declines that help (off unless configured; any policy): `frame_defer: K` - once the
TBR has dropped the frame (relax_frame), a merge that moves at most K pieces and grows
the other cluster's bounding box past the frame is set aside, neither asked nor
committed (after a deletion such merges are queued again; left over, filling places
their pieces). These are the long chains of declines of one look-alike piece outside
the image. See docs/results/puzzle-confidence.md for what it did; the variants measured
there and not kept (`decline_budget`, `defer_after`, `defer_to`, `single_damage`) are in
commit 299a20c, and a config naming one of them is refused.

SA interventions (`jisa` mode's supervisor sends them, any mode accepts them): deleting
pieces of a cluster turns them into singleton forests that reconnect through their
edges. A deletion that arrives while a merge or the trim frame awaits its answer is
applied right after the answer (after a trim answer, the pieces reconnect and the frame
is proposed again). When no merge is left, the agent proposes the trim frame
(`trim_approval`, `jisa` mode only); the supervisor approves it or moves/turns it
(decision `edit` with `{y, x, turns}`); then filling runs and `puzzle.solved` carries
the result.

States: waiting -> assembling -> (awaiting_merge <-> assembling) -> awaiting_trim ->
solved. Every transition is driven by an input event; nothing reads a clock.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from agents.interaction.profile import AnswerProfile, changed, profile_of
from bus_schema import Envelope, Event, key_expr
from bus_schema.events import (
    Error,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
    rejection,
    routed_to_agents,
)
from bus_schema.interventions import DeletePieces
from bus_schema.puzzle import PuzzleClusters, PuzzleSolved, PuzzleTask, is_placement
from bus_schema.tasks import MERGE_APPROVAL, TRIM_APPROVAL

from . import asking
from .asking import DEFAULT_THRESHOLD as DEFAULT_THRESHOLD  # re-exported (benchmarks)
from .asking import AskingRule
from .compatibility import Compatibility
from .entropy import edge_entropy, piece_entropies
from .pieces import piece_looks
from .render import render_layout
from .solver import SolverOptions, complete, finish
from .tbr import MergeProposal, TreeReconstruction, turn_coords
from .trimming import TrimFrame

Mode = Literal["autonomous", "sc", "jisa"]
#: (dy, dx, look): a single piece at offset (dy, dx) in the anchor piece's frame, showing
#: the pixels with look id `look` (see pieces.piece_looks).
SeamKey = tuple[int, int, int]
#: Declines of one arrangement after which the agent stops proposing it (learning from
#: interaction; 2 so that one mistaken decline does not bar a right placement for good).
LEARN_AFTER = 2
MAX_IMAGE_BYTES = 512 * 1024
#: Config keys of variants measured and not kept (docs/results/puzzle-confidence.md);
#: a config naming one is refused rather than silently run without it.
REMOVED_KEYS = ("decline_budget", "defer_after", "defer_to", "single_damage")


@dataclass
class PuzzleAgentState:
    agent_id: str
    mode: Mode
    #: when to ask: policy, threshold, sure_score, ask_cost, frame_defer (asking.py)
    rule: AskingRule
    merge_timeout_ns: int
    trim_timeout_ns: int
    max_requests: int
    options: SolverOptions
    phase: str = "waiting"
    task: PuzzleTask | None = None
    pieces: np.ndarray[Any, Any] | None = None
    compat: Compatibility | None = None
    tbr: TreeReconstruction | None = None
    entropies: np.ndarray[Any, Any] | None = None
    proposal: MergeProposal | None = None
    pending: str | None = None
    trim_solution: Any = None
    deferred: list[tuple[Envelope, DeletePieces]] = field(default_factory=list)
    #: pixel-look id of every piece in each of its 4 turns (equal ids: identical pixels)
    looks: np.ndarray[Any, Any] | None = None
    #: declines of one arrangement after which the agent stops proposing it (0: never)
    learn_after: int = 0
    #: learning from declines: anchor piece -> arrangements next to it, times declined
    declined: dict[int, Counter[SeamKey]] = field(default_factory=dict)
    requests: int = 0
    merges: int = 0
    counts: Counter[str] = field(default_factory=Counter)
    #: edges set aside by frame_defer (queued again after a deletion)
    outside: list[int] = field(default_factory=list)
    #: learning from answers: the supervisor's answer profile, from the config's
    #: `profile` and updated with every answer (None: the agent does not learn)
    learned: AnswerProfile | None = None
    #: the pending request's own probability that the answer changes its choice
    asked_p: float | None = None


def _error(env: Envelope, reason: str) -> Error:
    return rejection(env, reason, error_type="PuzzleRejected")


class PuzzleAgent:
    kind = "puzzle"
    wants_clock = False

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> PuzzleAgentState:
        for key in REMOVED_KEYS:
            if key in config:
                raise ValueError(f"{key} was measured and not kept "
                                 "(docs/results/puzzle-confidence.md); commit 299a20c has it")
        mode = config.get("mode", "jisa")
        if mode not in ("autonomous", "sc", "jisa"):
            raise ValueError(f"mode must be autonomous, sc or jisa, not {mode!r}")
        rule = AskingRule.from_config(config)
        learned = profile_of(config)
        return PuzzleAgentState(
            agent_id=agent_id, mode=mode, rule=rule,
            merge_timeout_ns=int(float(config.get("merge_timeout_s", 10.0)) * 1e9),
            trim_timeout_ns=int(float(config.get("trim_timeout_s", 30.0)) * 1e9),
            max_requests=int(config.get("max_requests", 500)),
            options=SolverOptions(), learn_after=int(config.get("learn_after", LEARN_AFTER)),
            learned=learned,
        )

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return (
            key_expr(session, "*", PuzzleTask.STREAM),
            *routed_to_agents(session),
        )

    def digest(self, state: PuzzleAgentState) -> str:
        h = hashlib.sha256(f"{state.phase}:{state.pending}:{state.requests}".encode())
        if state.tbr is not None:
            h.update(state.tbr.digest().encode())
        if state.learned is not None:
            h.update(repr(state.learned.digest_part()).encode())
        return h.hexdigest()[:16]

    # ------------------------------------------------------------ dispatch

    def step(self, state: PuzzleAgentState, env: Envelope
             ) -> tuple[PuzzleAgentState, Sequence[Event]]:
        body = env.body
        if isinstance(body, PuzzleTask):
            if body.target != state.agent_id:
                return state, ()
            if state.phase != "waiting":
                return state, [_error(env, "this agent already has a puzzle")]
            return state, self._start(state, body)
        if isinstance(body, HelpResponse | HelpTimeout):
            return state, self._answer(state, env, body)
        if isinstance(body, Intervention):
            if body.target != state.agent_id:
                return state, ()
            if not isinstance(body.body, DeletePieces):
                return state, [_error(env, f"a puzzle agent takes no {type(body.body).TYPE}")]
            return state, self._delete(state, env, body.body)
        return state, ()

    # ------------------------------------------------------------ assembly

    def _start(self, state: PuzzleAgentState, task: PuzzleTask) -> list[Event]:
        pieces = task.pieces.astype(np.float32)
        state.task = task
        state.pieces = pieces
        state.compat = Compatibility.from_pieces(pieces,
                                                 ambiguous_ties=state.options.ambiguous_ties)
        state.tbr = TreeReconstruction(
            state.compat, frame=(task.rows, task.cols) if state.options.frame_constraint
            else None, best_buddies_first=state.options.best_buddies_first,
            relax_frame=state.options.relax_frame, merge_support=state.options.merge_support)
        state.entropies = piece_entropies(pieces)
        state.looks = piece_looks(task.pieces)
        state.phase = "assembling"
        return self._advance(state)

    def _snapshot(self, state: PuzzleAgentState) -> PuzzleClusters:
        assert state.tbr is not None
        rows = []
        for cid in state.tbr.cluster_ids():
            lay = state.tbr.layout(cid)
            rows.append(np.column_stack([np.full(len(lay), cid), lay]))
        layout = np.concatenate(rows).astype(np.int32)
        biggest = len(state.tbr.layout(state.tbr.cluster_ids()[0]))
        return PuzzleClusters(state.phase, state.merges, biggest / len(layout), layout)

    def _advance(self, state: PuzzleAgentState) -> list[Event]:
        """Run the TBR until a merge needs the supervisor or no merge is left."""
        tbr, ent, compat, task = state.tbr, state.entropies, state.compat, state.task
        assert tbr is not None and ent is not None and compat is not None and task is not None
        rule = state.rule
        out: list[Event] = []
        while (proposal := tbr.propose()) is not None:
            if state.learn_after and state.declined and self._was_declined(state, proposal):
                # The supervisor declined this very picture (this piece, or a look-alike,
                # in the same place next to the same piece) `learn_after` times already.
                tbr.reject(proposal)
                state.counts["learned_declines"] += 1
                continue
            if rule.frame_defer and asking.outgrows_frame(tbr, proposal, task.rows,
                                                          task.cols, rule.frame_defer):
                # Past the frame: a wrong place by construction (or an overhang trimming
                # would cut); the piece's hole inside the frame is still to come.
                state.outside.append(tbr.set_aside(proposal))
                state.counts["outside_frame"] += 1
                continue
            # The supervisor's attention is finite: past `max_requests` merge requests
            # the agent goes on alone (documented; a puzzle with no usable
            # compatibility would otherwise ask about every candidate edge).
            if state.mode != "autonomous" and \
                    state.counts["merge_requests"] < state.max_requests:
                sc = asking.self_confidence(rule, tbr, compat, ent, proposal, state.learned)
                if sc is not None:
                    state.proposal = proposal
                    state.phase = "awaiting_merge"
                    out.append(self._merge_request(state, proposal, *sc))
                    out.append(self._snapshot(state))
                    return out
            tbr.commit(proposal)
            state.merges += 1
        return out + self._trim(state)

    def _request_id(self, state: PuzzleAgentState) -> str:
        state.requests += 1
        return f"{state.agent_id}-{state.requests}"

    def _merge_request(self, state: PuzzleAgentState, p: MergeProposal, metric: str,
                       value: float, threshold: float) -> HelpRequest:
        assert state.tbr is not None and state.pieces is not None and state.entropies is not None
        layout = state.tbr.proposal_layout(p)
        # Which part of the temporary cluster each piece comes from (0: cluster_a,
        # 1: cluster_b), so the supervisor can see whether the two parts continue each other.
        in_b = {int(q) for q in state.tbr.layout(p.cluster_b)[:, 0]}
        part = np.array([int(r[0]) in in_b for r in layout], dtype=np.int8)
        where = {int(r[0]): [int(r[1]), int(r[2])] for r in layout if r[0] in p.pieces}
        image = render_layout(state.pieces, layout)
        while image.nbytes > MAX_IMAGE_BYTES:
            image = image[::2, ::2]
        e = p.edge
        state.pending = self._request_id(state)
        state.counts["merge_requests"] += 1
        return HelpRequest(
            request_id=state.pending, requester=state.agent_id, task=MERGE_APPROVAL,
            sc_metric=metric, sc_value=self._remember_p(state, metric, value),
            sc_threshold=threshold,
            no_response_strategy="timeout_default", timeout_ns=state.merge_timeout_ns,
            blocking=True, default_decision="approve",
            payload={"cluster_a": p.cluster_a, "cluster_b": p.cluster_b,
                     "pieces": [e.piece_a, e.piece_b], "sides": [e.side_a, e.side_b],
                     "location": {str(k): v for k, v in where.items()},
                     "entropy": [round(edge_entropy(state.entropies, e.piece_a, e.side_a), 6),
                                 round(edge_entropy(state.entropies, e.piece_b, e.side_b), 6)]},
            arrays={"layout": layout.astype(np.int32), "part": part, "image": image},
        )

    @staticmethod
    def _remember_p(state: PuzzleAgentState, metric: str, value: float) -> float:
        """The request's SC value; a probability of error is kept to learn from the
        answer (as the recorded request has it, so the profile folded from the
        recording agrees)."""
        v = round(value, 6)
        state.asked_p = v if metric == "p_error" else None
        return v

    # ------------------------------------------------------------ answers

    def _answer(self, state: PuzzleAgentState, env: Envelope,
                body: HelpResponse | HelpTimeout) -> list[Event]:
        rid = body.request_id
        if not rid.startswith(f"{state.agent_id}-"):
            return []  # another agent's request
        if rid != state.pending:
            return [_error(env, f"no open request {rid!r} (unknown, or already answered)")]
        decision = body.decision if isinstance(body, HelpResponse) else body.outcome
        if state.phase == "awaiting_merge":
            # before anything is counted or learned: a rejected answer changes nothing
            why = self._merge_answer_error(state, body, decision)
            if why:
                return [_error(env, why)]
        if isinstance(body, HelpTimeout):
            state.counts["timeouts"] += 1
        else:
            state.counts[f"{body.decision}s"] += 1
            if state.learned is not None:  # a time-out teaches nothing of the person
                # Changed: what the agent would have done alone (approve) was not done.
                task = MERGE_APPROVAL if state.phase == "awaiting_merge" else TRIM_APPROVAL
                state.learned.update(task, changed(task, decision), predicted=state.asked_p)
        if state.phase == "awaiting_merge":
            return self._merge_answer(state, env, body, decision)
        return self._trim_answer(state, env, body, decision)

    @staticmethod
    def _merge_answer_error(state: PuzzleAgentState, body: HelpResponse | HelpTimeout,
                            decision: str) -> str:
        """Why an answer to the pending merge cannot be taken ('' when it can)."""
        assert state.tbr is not None and state.proposal is not None
        if decision in ("approve", "decline"):
            return ""
        if decision != "edit" or not isinstance(body, HelpResponse):
            return f"a merge takes approve, decline or edit, not {decision!r}"
        if not is_placement(body.edit):
            return "a placement is {y, x, turns}: integers, turns 0..3"
        return ""

    def _merge_answer(self, state: PuzzleAgentState, env: Envelope,
                      body: HelpResponse | HelpTimeout, decision: str) -> list[Event]:
        tbr, proposal = state.tbr, state.proposal
        assert tbr is not None and proposal is not None
        if decision == "approve":
            tbr.commit(proposal)
            state.merges += 1
        else:
            if state.learn_after:
                self._remember_decline(state, proposal)
            placed: int | str = ""
            if decision == "edit":
                assert isinstance(body, HelpResponse)
                placed = tbr.place(proposal, body.edit["y"], body.edit["x"],
                                   body.edit["turns"])
            if isinstance(placed, int):
                state.merges += 1
                state.counts["placed"] += 1
            else:
                # A decline, or a placement the assembly cannot take (a merge of two
                # clusters, a cell taken or with no neighbour): the proposed place is
                # wrong either way, and the coordinator has closed the request.
                tbr.reject(proposal)
                if placed:
                    state.proposal = None
                    return [_error(env, f"placement not made, taken as a decline: {placed}"),
                            *self._resume(state)]
        state.proposal = None
        return self._resume(state)

    def _resume(self, state: PuzzleAgentState) -> list[Event]:
        """Back to assembling: the deletions that waited for the answer, then on."""
        state.pending = None
        state.phase = "assembling"
        out: list[Event] = []
        deferred, state.deferred = state.deferred, []
        for denv, dbody in deferred:
            out += self._apply_delete(state, denv, dbody)
        return out + self._advance(state)

    # ------------------------------------------------------------ learning from declines

    @staticmethod
    def _seam_keys(state: PuzzleAgentState, p: MergeProposal) -> list[tuple[int, SeamKey]]:
        """What the supervisor sees where a single piece joins a cluster, anchored on each
        piece next to it: ``(anchor, (dy, dx, look))``, the offset and look (pixels as
        turned) of the single piece in the anchor's frame. A look-alike in the same place
        is the same picture. Merges of two larger clusters are never learned from: a
        mistaken decline there would bar a right merge of many pieces for good."""
        tbr, looks = state.tbr, state.looks
        assert tbr is not None and looks is not None
        kept = p.cluster_b if p.moved == p.cluster_a else p.cluster_a
        single_moved = tbr.cluster_size(p.moved) == 1
        single_kept = tbr.cluster_size(kept) == 1
        keys: list[tuple[int, SeamKey]] = []
        if not (single_moved or single_kept):
            return keys
        for a, b, dy, dx, dt in tbr.seam(p):
            if single_moved:
                keys.append((a, (dy, dx, int(looks[b, dt]))))
            if single_kept:
                back = -dt % 4
                uy, ux = turn_coords(-dy, -dx, back)
                keys.append((b, (uy, ux, int(looks[a, back]))))
        return keys

    def _was_declined(self, state: PuzzleAgentState, p: MergeProposal) -> bool:
        for anchor, key in self._seam_keys(state, p):
            seen = state.declined.get(anchor)
            if seen and seen[key] >= state.learn_after:
                return True
        return False

    def _remember_decline(self, state: PuzzleAgentState, p: MergeProposal) -> None:
        for anchor, key in set(self._seam_keys(state, p)):
            state.declined.setdefault(anchor, Counter())[key] += 1

    @staticmethod
    def _forget(state: PuzzleAgentState, pieces: set[int]) -> None:
        """Deleted pieces were judged misplaced: what was declined next to them no longer
        says anything."""
        for anchor in pieces:
            state.declined.pop(anchor, None)

    # ------------------------------------------------------------ SA: deletions

    def _delete(self, state: PuzzleAgentState, env: Envelope, body: DeletePieces) -> list[Event]:
        if state.phase in ("waiting", "solved"):
            return [_error(env, f"no deletions while {state.phase.replace('_', ' ')}")]
        if state.phase in ("awaiting_merge", "awaiting_trim"):
            state.deferred.append((env, body))
            return []
        return self._apply_delete(state, env, body) + self._advance(state)

    def _apply_delete(self, state: PuzzleAgentState, env: Envelope, body: DeletePieces
                      ) -> list[Event]:
        tbr = state.tbr
        assert tbr is not None
        if body.cluster not in tbr.cluster_ids():
            return [_error(env, f"no cluster {body.cluster}")]
        members = {int(p) for p in tbr.layout(body.cluster)[:, 0]}
        outside = sorted(set(body.pieces) - members)
        if outside or not body.pieces:
            return [_error(env, f"pieces {outside or '[]'} are not in cluster {body.cluster}")]
        tbr.delete_pieces(sorted(set(body.pieces)))
        if state.outside:
            # The assembly changed shape: what outgrew the frame may fit now.
            tbr.requeue(state.outside)
            state.outside = []
        self._forget(state, set(body.pieces))
        state.counts["deleted_pieces"] += len(set(body.pieces))
        state.counts["deletions"] += 1
        return []

    # ------------------------------------------------------------ trimming and filling

    def _trim(self, state: PuzzleAgentState) -> list[Event]:
        tbr, task = state.tbr, state.task
        assert tbr is not None and task is not None and state.pieces is not None
        o = state.options
        sol = finish(tbr, task.rows, task.cols, o.trim_candidates, o.trim_ties_only,
                     o.trim_by_confidence, o.fill_clusters)
        state.trim_solution = sol
        if state.mode != "jisa":
            return self._solved(state, sol.grid, sol.turns, sol.frame)
        main = tbr.layout(tbr.cluster_ids()[0])
        f = sol.frame
        state.pending = self._request_id(state)
        state.phase = "awaiting_trim"
        state.counts["trim_requests"] += 1
        state.asked_p = None
        image = render_layout(state.pieces, main)
        while image.nbytes > MAX_IMAGE_BYTES:
            image = image[::2, ::2]
        return [self._snapshot(state), HelpRequest(
            request_id=state.pending, requester=state.agent_id, task=TRIM_APPROVAL,
            sc_metric="none", sc_value=0.0, sc_threshold=0.0,
            no_response_strategy="timeout_default", timeout_ns=state.trim_timeout_ns,
            blocking=True, default_decision="approve",
            payload={"frame": {"y": f.y, "x": f.x, "height": f.height, "width": f.width,
                               "turns": f.turns}, "rows": task.rows, "cols": task.cols,
                     "cluster": tbr.cluster_ids()[0]},
            arrays={"layout": main.astype(np.int32), "image": image},
        )]

    def _trim_answer(self, state: PuzzleAgentState, env: Envelope,
                     body: HelpResponse | HelpTimeout, decision: str) -> list[Event]:
        tbr, task, sol = state.tbr, state.task, state.trim_solution
        assert tbr is not None and task is not None and sol is not None
        if state.deferred:
            # The supervisor deleted pieces of the assembly it was shown: the frame was
            # judged on a layout that no longer is. Reconnect them, then propose again.
            return self._resume(state)
        if decision != "edit":
            state.pending = None
            return self._solved(state, sol.grid, sol.turns, sol.frame)
        assert isinstance(body, HelpResponse)
        frame, why = self._edited_frame(tbr, task, body.edit)
        if frame is None:
            # Still awaiting a valid frame: ask again under a new id.
            state.pending = None
            return [_error(env, f"trim frame rejected: {why}"), *self._trim(state)]
        state.pending = None
        grid, turns = complete(tbr, task.rows, task.cols, frame, state.options.fill_clusters)
        return self._solved(state, grid, turns, frame)

    @staticmethod
    def _edited_frame(tbr: TreeReconstruction, task: PuzzleTask, edit: Any
                      ) -> tuple[TrimFrame | None, str]:
        if not isinstance(edit, dict) or not {"y", "x", "turns"} <= edit.keys():
            return None, "an edit needs integer y, x and turns"
        y, x, t = edit["y"], edit["x"], edit["turns"]
        if not all(type(v) is int for v in (y, x, t)) or t not in (0, 1, 2, 3):
            return None, "y, x must be integers and turns 0..3"
        main = tbr.layout(tbr.cluster_ids()[0])
        h, w = (task.rows, task.cols) if t % 2 == 0 else (task.cols, task.rows)
        ly, lx = int(main[:, 1].max()) + 1, int(main[:, 2].max()) + 1
        if y + h <= 0 or x + w <= 0 or y >= ly or x >= lx:
            return None, (f"a {w}x{h} frame at ({y}, {x}) does not overlap the assembly of "
                          f"{lx}x{ly} cells")
        inside = int(np.sum((main[:, 1] >= y) & (main[:, 1] < y + h) & (main[:, 2] >= x)
                            & (main[:, 2] < x + w)))
        return TrimFrame(y, x, h, w, t, inside, float(inside)), ""

    def _solved(self, state: PuzzleAgentState, grid: Any, turns: Any, frame: TrimFrame
                ) -> list[Event]:
        state.phase = "solved"
        return [self._snapshot(state), PuzzleSolved(
            grid=np.asarray(grid, np.int64), turns=np.asarray(turns, np.int64),
            frame=(frame.y, frame.x, frame.height, frame.width, frame.turns),
            merges=state.merges, requests=state.requests)]
