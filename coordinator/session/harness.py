"""In-process harnesses for the benchmarks and `jisa bench`: one puzzle solved by a
puzzle agent with the coordinator and the simulated supervisor, or one SLAM session,
run by `inprocess.run_in_process` (the same reducers, shells and lockstep rounds as
`jisa launch`, without Zenoh) and summarised."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from agents.puzzle.pieces import make_puzzle
from bus_schema import Event
from bus_schema.puzzle import PuzzleTask, PuzzleTruth
from coordinator.session.inprocess import run_in_process
from coordinator.session.puzzle_scenarios import PuzzleSpec, puzzle_scenario
from coordinator.session.slam_scenarios import slam_scenario
from coordinator.session.summary import application_summaries, end_reason
from recorder.puzzle_summary import puzzle_summary


def run_jisa_puzzle(image: np.ndarray[Any, Any], piece_size: int, seed: int, mode: str,
                    name: str = "image", supervisor: dict[str, Any] | None = None,
                    agent: dict[str, Any] | None = None) -> dict[str, Any]:
    """One puzzle (shuffled from `seed`, as the autonomous benchmark shuffles it) solved
    by a puzzle agent in `mode` with the coordinator and the simulated supervisor, all
    in one process; the record has the benchmark's keys plus the interaction counts.
    `supervisor` and `agent`: further config of the simulated supervisor and of the
    puzzle agent (e.g. `{"sc_policy": "expected_cost"}`)."""
    puzzle = make_puzzle(image, piece_size, seed)
    pieces = np.clip(np.rint(puzzle.pieces), 0, 255).astype(np.uint8)
    events: list[Event] = [
        PuzzleTask("puzzle1", name, puzzle.rows, puzzle.cols, pieces),
        PuzzleTruth("puzzle1", puzzle.rows, puzzle.cols, puzzle.origin.astype(np.int64),
                    puzzle.turns.astype(np.int64))]
    base = puzzle_scenario(mode, (PuzzleSpec("puzzle1", name, piece_size),), supervisor,
                           agent)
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


def run_slam_session(world: str, mode: str, laser: str, particles: int, seed: int,
                     sim_seconds: float = 900.0,
                     robot: dict[str, Any] | None = None,
                     supervisor: dict[str, Any] | None = None) -> dict[str, Any]:
    """One SLAM session in-process (the same reducers, shells and lockstep rounds as
    `jisa launch`, without Zenoh): the summary plus simulated and wall time. `robot`:
    further robot agent config (e.g. `{"filter": {"unbiased_refine": False}}`);
    `supervisor`: further simulated-supervisor config (e.g. `{"judge": "aligned"}`)."""
    sc = slam_scenario(mode, particles=particles, laser_range=laser, world=world,
                       sim_seconds=sim_seconds, robot=robot, supervisor=supervisor)
    t0 = time.perf_counter()
    res = run_in_process(sc, seed)
    wall = time.perf_counter() - t0
    # A benchmark row: the session's figures beside the SLAM block of its summary.
    return {"world": world, "mode": mode, "set": f"{laser}{particles}", "seed": seed,
            "reason": end_reason(res.reason, sc), "sim_seconds": res.sim_ns / 1e9,
            "wall_seconds": round(wall, 2), **application_summaries(sc, res.events)["slam"]}


@dataclass(frozen=True)
class SlamSessionCell:
    """One session of a mode comparison (`jisa bench slam --mode`, the loop grid of
    `benchmarks/slam_jisa.py`): world, mode, laser set, particles, seed, robot config."""

    world: str
    mode: str
    laser: str
    particles: int
    seed: int
    robot: dict[str, Any] | None = None
    sim_seconds: float = 900.0
    supervisor: dict[str, Any] | None = None

    def __str__(self) -> str:
        return f"{self.mode} {self.world} {self.laser}{self.particles} seed {self.seed}"


def run_slam_session_cell(cell: SlamSessionCell) -> dict[str, Any]:
    """The sweep's cell function for a session grid: `run_slam_session` of the cell."""
    return run_slam_session(cell.world, cell.mode, cell.laser, cell.particles, cell.seed,
                            cell.sim_seconds, robot=cell.robot, supervisor=cell.supervisor)
