"""The puzzle part of the console: what it has seen of each puzzle agent (its task, its
last clusters, whether it is solved) and the checks of what the person asks of a puzzle
(a deletion of pieces from a cluster, where a merge or a trim frame goes instead).

Pure like the reducer that holds it (`reducer.py`): `fold` takes one puzzle event into
the views and says what the log should say; `delete` and `placement_error` answer with
what to send or why not. The log, the revision and the intervention ids stay with the
reducer, which is common to every application.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from bus_schema import Envelope, key_expr
from bus_schema.events import HelpRequest
from bus_schema.interventions import DeletePieces
from bus_schema.puzzle import PuzzleClusters, PuzzleSolved, PuzzleTask, single_side
from bus_schema.tasks import MERGE_APPROVAL

from .protocol import Delete

EVENTS = (PuzzleTask, PuzzleClusters, PuzzleSolved)
"""The events `fold` takes."""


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


def subscriptions(session: str) -> tuple[str, ...]:
    """What every puzzle agent shows: its task, its clusters, its solution."""
    return tuple(key_expr(session, "*", e.STREAM) for e in EVENTS)


def single_part(r: HelpRequest) -> int | None:
    """The side (0 or 1) of a merge's temporary cluster that is its only single piece (the
    piece the merge moves), if there is one."""
    part, layout = r.arrays.get("part"), r.arrays.get("layout")
    if part is None or layout is None or len(part) != len(layout):
        return None
    return single_side(part)


def fold(puzzles: dict[str, PuzzleView], env: Envelope) -> str | None:
    """One of `EVENTS` into `puzzles`; the info line for the log, if it calls for one."""
    b = env.body
    if isinstance(b, PuzzleTask):
        puzzles[b.target] = PuzzleView(b.target, b.name, b.pieces, b.rows, b.cols)
    elif isinstance(b, PuzzleClusters):
        view = puzzles.get(env.source)
        if view is not None:
            view.phase, view.merges, view.completion = b.phase, b.merges, b.completion
            view.layout, view.stamp_ns = b.layout, env.stamp_ns
    elif isinstance(b, PuzzleSolved):
        view = puzzles.get(env.source)
        if view is not None:
            view.phase = "solved"
            return f"{env.source} solved ({b.merges} merges, {b.requests} requests)"
    return None


def placement_error(task: str, request: HelpRequest, edit: dict[str, float]) -> str | None:
    """Why the edit of a merge (a cell) or a trim (a frame) cannot be sent, if it cannot."""
    if "turns" not in edit:
        what = "cell" if task == MERGE_APPROVAL else "frame"
        return f"a {task} edit is a {what} {{y, x, turns}}, not {edit}"
    if task == MERGE_APPROVAL and single_part(request) is None:
        return "only a merge of a single piece can be placed elsewhere: nothing sent"
    return None


def delete(puzzles: dict[str, PuzzleView], a: Delete
           ) -> tuple[str, DeletePieces, str] | str:
    """The person's deletion of pieces: (target, intervention body, what the log says),
    or why it cannot be sent, checked against the puzzle's last clusters."""
    view = puzzles.get(a.target)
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
    return a.target, DeletePieces(a.cluster, a.pieces), \
        f"delete pieces {list(a.pieces)} of cluster {a.cluster} of {a.target}"
