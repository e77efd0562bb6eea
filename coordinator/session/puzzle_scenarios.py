"""Puzzle sessions: which agents run, and the tasks the clock source hands out
(shuffled pieces for each puzzle agent, the truth for the simulated supervisor). Their
summary is a fold of the recording: `recorder.puzzle_summary`."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.runtime.reducer import agent_seed
from bus_schema import Event
from bus_schema.puzzle import PuzzleSolved, PuzzleTask, PuzzleTruth
from coordinator.session.plan import AgentPlan, Scenario
from recorder.puzzle_summary import puzzle_summary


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
    from agents.puzzle.images import fit_for_puzzle, skimage_photograph
    from agents.puzzle.io import load_image

    image: np.ndarray[Any, Any]
    if spec.image.startswith("skimage:"):
        image = skimage_photograph(spec.image.split(":", 1)[1])
    else:
        image = load_image(spec.image)
    return fit_for_puzzle(np.asarray(image), spec.width, spec.height, spec.piece_size)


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


#: How the puzzle agents of a new session ask (agents/puzzle/asking.py): by expected
#: cost, with the ask_cost chosen on the calibration photographs, and the merges past
#: a dropped frame set aside (docs/results/puzzle-confidence.md). An agent config that
#: names its own `sc_policy` (e.g. the paper's "entropy") overrides it.
ASKING = {"sc_policy": "expected_cost", "ask_cost": 0.7, "frame_defer": 20}
#: How the simulated supervisor of a new session answers: a wrong merge of a single
#: piece with where the piece goes, when it can see that (agents/supervisor/sim.py:
#: `place`; docs/interaction.md). A recorded config without the key only declines.
SUPERVISING = {"place": True}


def puzzle_scenario(mode: str, specs: Sequence[PuzzleSpec] = DEFAULT_PUZZLES,
                    supervisor: dict[str, Any] | None = None,
                    agent: dict[str, Any] | None = None) -> Scenario:
    sup = {"sa": mode == "jisa", "trim": mode == "jisa", **SUPERVISING, **(supervisor or {})}
    agents = [AgentPlan("coordinator", "coordinator", {"supervisors": ["supervisor"],
                                                       "queue_policy": "cost",
                                                       "availability": True})]
    agents += [AgentPlan(s.agent_id, "puzzle", {"mode": mode, **ASKING, **(agent or {})})
               for s in specs]
    agents += [AgentPlan("supervisor", "sim-supervisor", sup)]
    return Scenario(
        name=f"puzzle-{mode}" if mode != "jisa" else "puzzle",
        description=f"{len(specs)} puzzle agents ({mode}), one simulated supervisor, the "
        "JISA coordinator",
        agents=tuple(agents), sim_seconds=3600.0, tick_s=0.1, rate=0.0,
        initial_events=lambda seed: puzzle_events(specs, seed),
        done_when=tuple((s.agent_id, PuzzleSolved.KIND) for s in specs),
        summarize={"puzzle": puzzle_summary},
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
