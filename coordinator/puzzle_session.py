"""Puzzle sessions: the tasks the clock source hands out (shuffled pieces for each
puzzle agent, the truth for the simulated supervisor), and the summary of a recording
(accuracy per puzzle next to its interaction counts, as in the paper's table)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.runtime.reducer import agent_seed
from bus_schema import Envelope, Event
from bus_schema.events import HelpRequest, HelpResponse, HelpTimeout, Intervention
from bus_schema.puzzle import PuzzleSolved, PuzzleTask, PuzzleTruth

from .scenarios import AgentPlan, Scenario


@dataclass(frozen=True)
class PuzzleSpec:
    agent_id: str
    image: str
    """`skimage:NAME` for a photograph shipped with scikit-image, or a file path."""
    piece_size: int = 28
    width: int = 672
    height: int = 504


DEFAULT_PUZZLES = (PuzzleSpec("puzzle1", "skimage:chelsea"),
                   PuzzleSpec("puzzle2", "skimage:coffee"))


def load_spec_image(spec: PuzzleSpec) -> np.ndarray[Any, Any]:
    from agents.puzzle.images import fit_to, skimage_photograph
    from agents.puzzle.io import load_image

    image: np.ndarray[Any, Any]
    if spec.image.startswith("skimage:"):
        image = skimage_photograph(spec.image.split(":", 1)[1])
    else:
        image = load_image(spec.image)
    return fit_to(np.asarray(image), spec.width, spec.height)


def puzzle_events(specs: Sequence[PuzzleSpec], seed: int) -> list[Event]:
    from agents.puzzle.pieces import make_puzzle

    out: list[Event] = []
    for spec in specs:
        puzzle = make_puzzle(load_spec_image(spec), spec.piece_size,
                             agent_seed(seed, spec.agent_id) % (1 << 32))
        pieces = np.clip(np.rint(puzzle.pieces), 0, 255).astype(np.uint8)
        out.append(PuzzleTask(spec.agent_id, spec.image, puzzle.rows, puzzle.cols, pieces))
        out.append(PuzzleTruth(spec.agent_id, puzzle.rows, puzzle.cols,
                               puzzle.origin.astype(np.int64), puzzle.turns.astype(np.int64)))
    return out


#: Interaction counts of every puzzle row, present when they are 0 too.
COUNT_KEYS = ("requests", "merge_requests", "trim_requests", "approved", "declined",
              "timed_out", "trim_edits", "open", "rejected_answers", "deleted_pieces",
              "deletions", "interventions")


def _union_ns(spans: Sequence[tuple[int, int]]) -> int:
    """Length of the union of the time spans (overlaps counted once)."""
    total, end = 0, None
    for a, b in sorted(spans):
        if end is None or a > end:
            total, end = total + (b - a), b
        elif b > end:
            total, end = total + (b - end), b
    return total


def interaction_counts(events: Sequence[Envelope], agents: Sequence[str]
                       ) -> tuple[dict[str, dict[str, Any]], float]:
    """Per puzzle agent, what the recording shows of its interactions with the
    supervisor, and the supervisor's busy time over all of them.

    Every request is closed once, by the coordinator: it passes on the supervisor's
    answer (`approved`, `declined`, `trim_edits`) or applies the no-response strategy
    (`timed_out`: a `help.timeout` with a decision; a re-request keeps it open); what is
    not closed when the recording ends is `open`. So `requests` (= `merge_requests` +
    `trim_requests`) = `approved` + `declined` + `timed_out` + `trim_edits` + `open`.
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
    requester: dict[str, str] = {}
    task: dict[str, str] = {}
    first_offer: dict[str, int] = {}
    spans: dict[str, list[tuple[int, int]]] = {a: [] for a in agents}
    closed: set[str] = set()
    end_ns = max((e.stamp_ns for e in events), default=0)
    for e in events:
        b = e.body
        if isinstance(b, HelpRequest):
            if e.source in per:
                requester[b.request_id], task[b.request_id] = e.source, b.task
                kind = "trim_requests" if b.task == "trim_approval" else "merge_requests"
                per[e.source]["requests"] += 1
                per[e.source][kind] += 1
            elif e.source == "coordinator":
                # Recorded in order of arrival at the recorder: the small offer (by
                # reference) may come in before the large request it offers.
                first_offer.setdefault(b.request_id, e.stamp_ns)
            continue
        if isinstance(b, HelpResponse | HelpTimeout) and b.request_id in requester \
                and e.source == "coordinator":
            rid = b.request_id
            agent = requester[rid]
            if isinstance(b, HelpTimeout):
                if b.outcome == "rerequest":
                    continue
                per[agent]["timed_out"] += 1
            elif b.decision == "edit":
                per[agent]["trim_edits" if task[rid] == "trim_approval" else "edits"] += 1
            else:
                per[agent]["approved" if b.decision == "approve" else "declined"] += 1
            closed.add(rid)
            if rid in first_offer:
                spans[agent].append((first_offer[rid], e.stamp_ns))
            if (agent, e.id) in rejected:
                per[agent]["rejected_answers"] += 1
        elif isinstance(b, Intervention) and e.source == "coordinator" and b.target in per \
                and (b.target, e.id) not in rejected:
            per[b.target]["interventions"] += 1
            if isinstance(b.body, DeletePieces):
                per[b.target]["deletions"] += 1
                per[b.target]["deleted_pieces"] += len(set(b.body.pieces))
    for rid, agent in requester.items():
        if rid not in closed:
            per[agent]["open"] += 1
            if rid in first_offer:
                spans[agent].append((first_offer[rid], end_ns))
    rows = {a: {**{k: 0 for k in COUNT_KEYS}, **dict(per[a]),
                "supervisor_busy_s": _union_ns(spans[a]) / 1e9} for a in agents}
    return rows, _union_ns([s for a in agents for s in spans[a]]) / 1e9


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
            "supervisor_busy_s": busy_s}


def puzzle_scenario(mode: str, specs: Sequence[PuzzleSpec] = DEFAULT_PUZZLES,
                    supervisor: dict[str, Any] | None = None,
                    agent: dict[str, Any] | None = None) -> Scenario:
    sup = {"sa": mode == "jisa", "trim": mode == "jisa", **(supervisor or {})}
    agents = [AgentPlan("coordinator", "coordinator", {"supervisors": ["supervisor"]})]
    agents += [AgentPlan(s.agent_id, "puzzle", {"mode": mode, **(agent or {})}) for s in specs]
    agents += [AgentPlan("supervisor", "sim-supervisor", sup)]
    return Scenario(
        name=f"puzzle-{mode}" if mode != "jisa" else "puzzle",
        description=f"{len(specs)} puzzle agents ({mode}), one simulated supervisor, the "
        "JISA coordinator",
        agents=tuple(agents), sim_seconds=3600.0, tick_s=0.1, rate=0.0,
        initial_events=lambda seed: puzzle_events(specs, seed),
        done_when=tuple((s.agent_id, PuzzleSolved.KIND) for s in specs),
        summarize=puzzle_summary,
    )


#: The scenarios whose puzzle agents `jisa launch --image/--agents/--mode` may replace,
#: with the mode each runs them in by default.
PUZZLE_SCENARIO_MODES = {"puzzle": "jisa", "puzzle-sc": "sc", "puzzle-autonomous": "autonomous",
                         "full": "jisa"}


def puzzle_specs(images: Sequence[str] | None, agents: int | None) -> tuple[PuzzleSpec, ...]:
    """K puzzle agents `puzzle1..puzzleK` dealt the images in turn (the default pair,
    chelsea and coffee, without `images`); K defaults to one agent per image. Every
    image is checked here, so a bad one is reported before any process starts."""
    from agents.puzzle.errors import PuzzleInputError

    sources = list(images) if images else [s.image for s in DEFAULT_PUZZLES]
    k = len(sources) if agents is None else agents
    if k < 1:
        raise ValueError(f"--agents must be at least 1, not {k}")
    if images and len(images) > k:
        raise ValueError(f"{len(images)} images for {k} puzzle agent(s): give at most one "
                         "image per agent, or more --agents")
    specs = tuple(PuzzleSpec(f"puzzle{i + 1}", sources[i % len(sources)]) for i in range(k))
    for spec in {s.image: s for s in specs}.values():
        try:
            load_spec_image(spec)
        except PuzzleInputError as exc:
            raise ValueError(str(exc)) from None
    return specs


def scenario_with_puzzles(name: str, images: Sequence[str] | None = None,
                          agents: int | None = None, mode: str | None = None) -> Scenario:
    """Scenario `name` (one of `PUZZLE_SCENARIO_MODES`) with its puzzle agents as asked:
    `puzzle_specs(images, agents)`, run in `mode` (default the scenario's). The full
    scenario's puzzles run in jisa mode only (they share its supervisor with the SLAM
    agents)."""
    from agents.puzzle.runs import MODES

    if name not in PUZZLE_SCENARIO_MODES:
        raise ValueError(f"scenario {name!r} has no puzzle agents: --image, --agents and "
                         f"--mode apply to {', '.join(PUZZLE_SCENARIO_MODES)}")
    if mode is not None and mode not in MODES:
        raise ValueError(f"--mode must be one of {', '.join(MODES)}, not {mode!r}")
    if name == "full" and mode not in (None, "jisa"):
        raise ValueError("the full scenario runs its puzzles in jisa mode; for "
                         f"{mode} use --scenario puzzle --mode {mode}")
    specs = puzzle_specs(images, agents)
    if name == "full":
        from .slam_session import full_scenario

        return full_scenario(specs)
    return puzzle_scenario(mode or PUZZLE_SCENARIO_MODES[name], specs)


def run_jisa_puzzle(image: np.ndarray[Any, Any], piece_size: int, seed: int, mode: str,
                    name: str = "image", supervisor: dict[str, Any] | None = None
                    ) -> dict[str, Any]:
    """One puzzle (shuffled from `seed`, as the autonomous benchmark shuffles it) solved
    by a puzzle agent in `mode` with the coordinator and the simulated supervisor, all
    in one process; the record has the benchmark's keys plus the interaction counts."""
    import time

    from agents.puzzle.pieces import make_puzzle

    from .inprocess import run_in_process

    puzzle = make_puzzle(image, piece_size, seed)
    pieces = np.clip(np.rint(puzzle.pieces), 0, 255).astype(np.uint8)
    events: list[Event] = [
        PuzzleTask("puzzle1", name, puzzle.rows, puzzle.cols, pieces),
        PuzzleTruth("puzzle1", puzzle.rows, puzzle.cols, puzzle.origin.astype(np.int64),
                    puzzle.turns.astype(np.int64))]
    base = puzzle_scenario(mode, (PuzzleSpec("puzzle1", name, piece_size),), supervisor)
    from dataclasses import replace

    sc = replace(base, initial_events=lambda s: events, sim_seconds=1e6)
    start = time.perf_counter()
    res = run_in_process(sc, seed)
    seconds = time.perf_counter() - start
    row = puzzle_summary(res.events)["puzzles"]["puzzle1"]
    if row["direct"] is None:  # not solved within the simulated time: say so, score 0
        row.update(direct=0.0, neighbor=0.0, perfect=False, unsolved=True,
                   direct_appearance=0.0)
    return {**row, "seconds": seconds, "sim_seconds": res.sim_ns / 1e9,
            "piece_size": piece_size}
