"""The summary of a puzzle session's recording: accuracy per puzzle next to its
interaction counts, as in the paper's table (what `summary.json`, `jisa inspect` and
the benchmarks report). A pure fold of the recorded events."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from bus_schema import Envelope
from bus_schema.events import COORDINATOR, HelpTimeout, Intervention
from bus_schema.puzzle import PuzzleSolved, PuzzleTask, PuzzleTruth
from bus_schema.tasks import TRIM_APPROVAL
from recorder.availability import availability_summary
from recorder.request_waits import RequestLife, busy_ns, end_of, request_lives, wait_table

#: Interaction counts of every puzzle row, present when they are 0 too.
COUNT_KEYS = ("requests", "merge_requests", "trim_requests", "approved", "declined",
              "timed_out", "placed", "trim_edits", "open", "rejected_answers", "deleted_pieces",
              "deletions", "interventions")


def interaction_counts(events: Sequence[Envelope], agents: Sequence[str]
                       ) -> tuple[dict[str, dict[str, Any]], float]:
    """Per puzzle agent, what the recording shows of its interactions with the
    supervisor, and the supervisor's busy time over all of them.

    Every request is closed once, by the coordinator: it passes on the supervisor's
    answer (`approved`, `declined`, `placed`: a merge answered with where the piece
    goes, `trim_edits`) or applies the no-response strategy
    (`timed_out`: a `help.timeout` with a decision; a re-request keeps it open); what is
    not closed when the recording ends is `open`. So `requests` (= `merge_requests` +
    `trim_requests`) = `approved` + `declined` + `placed` + `timed_out` + `trim_edits` +
    `open`.
    Answers the coordinator refuses (late, duplicate, of the wrong type, from someone
    who is not a supervisor) close nothing and count nowhere; `rejected_answers` are
    closes the agent itself then refused with an `error` (a trim frame out of bounds).
    `deleted_pieces` (in `deletions`) and `interventions` count the interventions the
    coordinator routed to the agent and the agent applied.

    `supervisor_busy_s`: simulated seconds during which a request of the agent was
    before the supervisor, from its first offer (the coordinator forwarding it) to its
    close, or to the end of the recording while open. The second value is the same over
    all agents, overlapping offers counted once.
    """
    from bus_schema.events import Error
    from bus_schema.interventions import DeletePieces

    rejected = {(e.source, tuple(e.body.rejected_id)) for e in events
                if isinstance(e.body, Error) and e.body.rejected_id}
    per: dict[str, Counter[str]] = {a: Counter() for a in agents}
    lives: dict[str, list[RequestLife]] = {a: [] for a in agents}
    for life in request_lives(events).values():
        if life.requester not in per:
            continue
        count = per[life.requester]
        lives[life.requester].append(life)
        count["requests"] += 1
        count["trim_requests" if life.task == TRIM_APPROVAL else "merge_requests"] += 1
        b = life.close
        if b is None:
            count["open"] += 1
        elif isinstance(b, HelpTimeout):
            count["timed_out"] += 1
        elif b.decision == "edit":
            count["trim_edits" if life.task == TRIM_APPROVAL else "placed"] += 1
        else:
            count["approved" if b.decision == "approve" else "declined"] += 1
        if life.close_id is not None and (life.requester, life.close_id) in rejected:
            count["rejected_answers"] += 1
    for e in events:
        iv = e.body
        if isinstance(iv, Intervention) and e.source == COORDINATOR and iv.target in per \
                and (iv.target, e.id) not in rejected:
            per[iv.target]["interventions"] += 1
            if isinstance(iv.body, DeletePieces):
                per[iv.target]["deletions"] += 1
                per[iv.target]["deleted_pieces"] += len(set(iv.body.pieces))
    end_ns = end_of(events)
    rows = {a: {**{k: 0 for k in COUNT_KEYS}, **dict(per[a]),
                "supervisor_busy_s": busy_ns(lives[a], end_ns) / 1e9} for a in agents}
    return rows, busy_ns([x for a in agents for x in lives[a]], end_ns) / 1e9


def puzzle_summary(events: list[Envelope]) -> dict[str, Any]:
    from agents.puzzle.metrics import accuracy, appearance_direct, to_placement, upright_pieces

    truths = {e.body.target: e.body for e in events if isinstance(e.body, PuzzleTruth)}
    tasks = {e.body.target: e.body for e in events if isinstance(e.body, PuzzleTask)}
    solved = {e.source: e.body for e in events if isinstance(e.body, PuzzleSolved)}
    counts, busy_s = interaction_counts(events, sorted(truths))
    puzzles = {}
    for agent, truth in sorted(truths.items()):
        row: dict[str, Any] = {"image": tasks[agent].name if agent in tasks else None,
                               "pieces": len(truth.origin), "rows": truth.rows,
                               "cols": truth.cols, **counts[agent]}
        sol = solved.get(agent)
        if sol is not None:
            piece, q = to_placement(sol.grid, sol.turns, truth.origin, truth.turns)
            acc = accuracy(piece, q)
            row.update(direct=acc.direct, neighbor=acc.neighbor, perfect=acc.perfect,
                       merges=sol.merges, placement=np.stack([piece, q], -1).tolist())
            task = tasks.get(agent)
            if task is not None:
                # Secondary figure (metrics.appearance_direct): look-alikes count as right.
                row["direct_appearance"] = appearance_direct(
                    piece, q, upright_pieces(task.pieces, truth.origin, truth.turns))
        else:
            row.update(direct=None, neighbor=None, perfect=False)
        puzzles[agent] = row
    done = [p for p in puzzles.values() if p["direct"] is not None]
    return {"puzzles": puzzles, "solved": len(done), "mean_direct":
            float(np.mean([p["direct"] for p in done])) if done else None,
            "mean_neighbor": float(np.mean([p["neighbor"] for p in done])) if done else None,
            "perfect": sum(bool(p["perfect"]) for p in puzzles.values()),
            "supervisor_busy_s": busy_s,
            "request_waits": wait_table(events, sorted(truths)),
            "supervisor_availability": availability_summary(events)}
