"""`jisa puzzle solve` and `jisa bench puzzle`: thin shells over the puzzle library.

An IMAGE is a file path or ``skimage:NAME`` for a photograph shipped with
scikit-image; both are brought to 672x504 (432 pieces of 28 px), as sessions bring
them, unless ``--resize WxH`` or ``--resize none``.
Heavy imports stay inside the functions so that ``jisa --help`` stays fast.
"""

from __future__ import annotations

import statistics
import sys
import warnings
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from coordinator.cli.common import (
    Cluster,
    check_cluster,
    fail,
    output_file,
    sweep_failed,
    write_json,
)

app = typer.Typer(no_args_is_help=True, rich_markup_mode="markdown",
                  help="Jigsaw-puzzle agent: solve puzzles autonomously.")

SKIMAGE_PREFIX = "skimage:"
#: Per-puzzle interaction figures of the sc and jisa modes (means in the table and the
#: JSON summary; `recorder.puzzle_summary.interaction_counts` defines them).
INTERACTION_COUNTS = ("requests", "approved", "declined", "placed", "timed_out", "deleted_pieces",
                      "trim_edits", "supervisor_busy_s")


@app.callback()
def _group() -> None:
    """Jigsaw-puzzle agent: solve puzzles autonomously."""


def _parse_resize(value: str | None) -> tuple[int, int] | str | None:
    """None -> default behaviour; 'none' -> keep native size; 'WxH' -> that size."""
    if value is None:
        return "default"
    if value.lower() == "none":
        return None
    try:
        w_text, h_text = value.lower().split("x")
        w, h = int(w_text), int(h_text)
    except ValueError:
        raise fail(f"--resize must look like 672x504 or 'none', got {value!r}") from None
    if w < 1 or h < 1:
        raise fail(f"--resize must be positive, got {value!r}")
    return w, h


def _load(source: str, resize: tuple[int, int] | str | None, piece_size: int = 28) -> Any:
    from agents.puzzle.images import BENCHMARK_SIZE, fit_for_puzzle, skimage_photograph
    from agents.puzzle.io import load_image

    image: Any
    if source.startswith(SKIMAGE_PREFIX):
        image = skimage_photograph(source[len(SKIMAGE_PREFIX) :])
        size = BENCHMARK_SIZE if resize == "default" else resize
    else:
        image = load_image(source)
        size = BENCHMARK_SIZE if resize == "default" else resize
    if isinstance(size, tuple):
        # as sessions do: a file too small to make a puzzle is refused, not blown up
        image = fit_for_puzzle(image, size[0], size[1], piece_size)
    return image


def _solve(source: str, piece_size: int, seed: int, resize: tuple[int, int] | str | None,
           mode: str = "autonomous", agent: dict[str, Any] | None = None
           ) -> tuple[Any, list[str]]:
    """Load and solve one puzzle: the result and the warnings it gave (PuzzleInputError
    for a bad input). The sc and jisa modes run the puzzle agent with the JISA
    coordinator and the simulated supervisor in one process (the same reducers as a
    multi-process session)."""
    from agents.puzzle.runs import run_puzzle

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        image = _load(source, resize, piece_size)
        if mode == "autonomous":
            result = run_puzzle(image, piece_size, seed)
        else:
            from coordinator.session.harness import run_jisa_puzzle

            record = run_jisa_puzzle(image, piece_size, seed, mode, name=source,
                                     agent=agent)
            record.pop("placement", None)
            result = (record, None, None)  # type: ignore[assignment]
    return result, [f"warning: {source}: {w.message}" for w in caught
                    if issubclass(w.category, UserWarning)]


def _run(source: str, piece_size: int, seed: int, resize: tuple[int, int] | str | None,
         mode: str = "autonomous", agent: dict[str, Any] | None = None) -> Any:
    """`_solve` with input errors and warnings turned into messages."""
    from agents.puzzle.errors import PuzzleInputError

    try:
        result, said = _solve(source, piece_size, seed, resize, mode, agent)
    except PuzzleInputError as exc:
        raise fail(str(exc)) from None
    for line in said:
        typer.echo(line, err=True)
    return result


def _bench_cell(cell: tuple[str, int, int, tuple[int, int] | str | None, str,
                            dict[str, Any]]) -> tuple[dict[str, Any], list[str]]:
    """One puzzle of `jisa bench puzzle` (image, piece size, seed, resize, mode, asking
    config): its row and its warnings (the sweep's cell function)."""
    source, piece_size, seed, size, mode, agent = cell
    (record, _, _), said = _solve(source, piece_size, seed, size, mode, agent)
    # an autonomous run asks nothing: its counts are zeros, not absent
    return ({"image": source, "seed": seed, "mode": mode,
             **dict.fromkeys(INTERACTION_COUNTS, 0), **record}, said)


def _asking(policy: str, ask_cost: float | None, threshold: float | None, learn: bool
            ) -> dict[str, Any]:
    """The puzzle agents' asking config from the bench's flags (new sessions' rule with
    the flags' changes)."""
    from coordinator.session.puzzle_scenarios import ASKING

    if policy not in ("expected_cost", "entropy"):
        raise fail(f"--policy must be expected_cost or entropy, not {policy!r}")
    if ask_cost is not None and policy != "expected_cost":
        raise fail("--ask-cost applies to --policy expected_cost")
    if threshold is not None and policy != "entropy":
        raise fail("--threshold applies to --policy entropy")
    if ask_cost is not None and not ask_cost >= 0:
        raise fail(f"--ask-cost must be >= 0, not {ask_cost:g}")
    agent: dict[str, Any] = dict(ASKING) if policy == "expected_cost" else \
        {"sc_policy": "entropy"}
    if ask_cost is not None:
        agent["ask_cost"] = ask_cost
    if threshold is not None:
        agent["sc_threshold"] = threshold
    if learn:
        agent["learn_from_answers"] = True
    return agent


def _check_json(path: Path | None) -> None:
    """Refuse a --json that cannot be written before the work, not after it."""
    if path is not None:
        output_file(path, "--json")


def _write_json(path: Path, data: dict[str, Any]) -> None:
    write_json(path, data, indent=1, sort_keys=False)


PieceSize = Annotated[int, typer.Option("--piece-size", "-p", help="Side of a square piece, px.")]


@app.command()
def solve(
    image: Annotated[str, typer.Argument(help="Image file, or skimage:NAME.")],
    piece_size: PieceSize = 28,
    seed: Annotated[int, typer.Option(help="Seed of the shuffle and rotations.")] = 0,
    out: Annotated[Path | None, typer.Option("-o", "--out", help="Write the solved image "
                                             "here.")] = None,
    json_path: Annotated[Path | None, typer.Option("--json", help="Write the result here.")] = None,
    resize: Annotated[
        str | None, typer.Option(help="WxH, or 'none' (default: 672x504, as sessions)")
    ] = None,
) -> None:
    """Solve one puzzle autonomously and print its accuracy; --out writes the solution
    in the photograph's orientation."""
    size = _parse_resize(resize)
    _check_json(json_path)
    if out is not None:
        from agents.puzzle.errors import PuzzleInputError
        from agents.puzzle.io import check_writable_image

        try:
            check_writable_image(out)
        except PuzzleInputError as exc:
            raise fail(str(exc)) from None
    record, puzzle, solution = _run(image, piece_size, seed, size)
    record = {"image": image, "seed": seed, "mode": "autonomous", **record}
    if out is not None:
        from agents.puzzle.errors import PuzzleInputError
        from agents.puzzle.io import save_image
        from agents.puzzle.metrics import best_rotation, to_placement
        from agents.puzzle.render import render_grid

        # The command cut the puzzle, so it knows the photograph's orientation; the
        # solver knows its picture only up to a quarter (or half) turn.
        piece, q = to_placement(solution.grid, solution.turns, puzzle.origin, puzzle.turns)
        quarter = best_rotation(piece, q)
        image_out = np.rot90(render_grid(puzzle.pieces, solution.grid, solution.turns),
                             quarter)
        try:
            save_image(out, np.ascontiguousarray(image_out))
        except PuzzleInputError as exc:
            raise fail(str(exc)) from None
        record["written_turned"] = quarter
    if json_path is not None:
        _write_json(json_path, record)
    typer.echo(
        f"{image}: {record['pieces']} pieces ({record['rows']}x{record['cols']}), "
        f"direct {record['direct']:.1%}, neighbor {record['neighbor']:.1%}, "
        f"perfect {record['perfect']}, {record['seconds']:.2f} s"
    )
    if out is not None:
        turned = record["written_turned"]
        typer.echo(f"wrote {out} in the photograph's orientation"
                   + (f" (the solver's picture turned {turned * 90} degrees: on its own it "
                      "knows the picture only up to a quarter or half turn)" if turned else ""))


def bench(
    images: Annotated[
        list[str] | None, typer.Argument(help="Image files and/or skimage:NAME.")
    ] = None,
    piece_size: PieceSize = 28,
    seeds: Annotated[int, typer.Option(help="Seeds per image (0..K-1).")] = 1,
    mode: Annotated[list[str] | None, typer.Option(
        help="autonomous (default), sc or jisa; repeatable or comma-separated "
        "(autonomous,sc,jisa), to compare them")] = None,
    skimage: Annotated[bool, typer.Option(help="Add all scikit-image photographs.")] = False,
    json_path: Annotated[Path | None, typer.Option(
        "-o", "--out", "--json", help="Write the results here (JSON).")] = None,
    resize: Annotated[
        str | None, typer.Option(help="WxH, or 'none' (default: 672x504 for skimage:)")
    ] = None,
    policy: Annotated[str, typer.Option(
        help="sc and jisa modes: when the puzzle agent asks: expected_cost (new sessions') "
        "or entropy (the paper's)")] = "expected_cost",
    ask_cost: Annotated[float | None, typer.Option(
        help="expected_cost: the price of a request in misplaced pieces (default: new "
        "sessions' 0.7)")] = None,
    threshold: Annotated[float | None, typer.Option(
        help="entropy: the GLCM entropy threshold in bits (default 2.25)")] = None,
    learn: Annotated[bool, typer.Option(
        help="sc and jisa modes: the agent learns from the supervisor's answers")] = False,
    cluster: Cluster = "local",
) -> None:
    """Solve many puzzles; print a table per image and the mean; optionally write JSON.

    The sc and jisa modes report the supervisor's effort next to the accuracy (requests,
    approvals, declines, time-outs, busy seconds). The curve of accuracy against
    requests over a sweep of both rules' knobs is `python benchmarks/puzzle_effort.py`
    (JSON and PNG)."""
    import resource

    from rich.console import Console
    from rich.progress import MofNCompleteColumn, Progress
    from rich.table import Table

    from agents.puzzle.errors import PuzzleInputError
    from agents.puzzle.images import SKIMAGE_PHOTOGRAPHS
    from agents.puzzle.runs import MODES
    from coordinator.cli.tables import print_table
    from coordinator.session.sweep import CellFailure, SweepError, run_cells

    _check_json(json_path)
    check_cluster(cluster)
    sources = list(images or [])
    if skimage:
        sources += [SKIMAGE_PREFIX + n for n in SKIMAGE_PHOTOGRAPHS]
    if not sources:
        raise fail("give at least one IMAGE or --skimage")
    if seeds < 1:
        raise fail(f"--seeds must be at least 1, got {seeds}")
    # repeatable, and each value may be a comma-separated list: --mode autonomous,sc,jisa
    modes = [m for value in (mode or ["autonomous"]) for m in value.split(",") if m]
    for m in modes:
        if m not in MODES:
            raise fail(f"unknown mode {m!r} (available: {', '.join(MODES)})")
    size = _parse_resize(resize)
    agent = _asking(policy, ask_cost, threshold, learn)
    cells = [(source, piece_size, seed, size, m, agent)
             for source in sources for m in modes for seed in range(seeds)]
    console = Console(stderr=True)
    with Progress(*Progress.get_default_columns(), MofNCompleteColumn(), console=console,
                  transient=True, disable=not console.is_terminal) as progress:
        task = progress.add_task("solving", total=len(cells))

        def advance(i: int, outcome: Any, done: int, total: int) -> None:
            if not isinstance(outcome, CellFailure):
                for line in outcome[1]:
                    progress.console.print(line, markup=False, highlight=False,
                                           soft_wrap=True)
            progress.update(task, completed=done,
                            description=f"{cells[i][0]} seed {cells[i][2]} done")

        try:
            results = [row for row, _ in run_cells(
                _bench_cell, cells, cluster, advance,
                describe=lambda c: f"{c[4]} {c[0]} seed {c[2]}")]
        except PuzzleInputError as exc:
            raise fail(str(exc)) from None
        except SweepError as exc:
            raise sweep_failed(exc) from None
    summary: dict[str, Any] = {}
    table = Table(title=f"puzzle benchmark ({piece_size} px pieces)")
    for col in ("mode", "image", "pieces", "direct", "neighbor", "perfect", "look-alike",
                "seconds", *(k.replace("_", " ") for k in INTERACTION_COUNTS)):
        left = col in ("mode", "image")
        table.add_column(col, justify="left" if left else "right", no_wrap=left)
    for m in modes:
        mine = [r for r in results if r["mode"] == m]
        for source in sources:
            rs = [r for r in mine if r["image"] == source]
            table.add_row(
                m,
                source,
                str(rs[0]["pieces"]),
                f"{statistics.fmean(r['direct'] for r in rs):.1%}",
                f"{statistics.fmean(r['neighbor'] for r in rs):.1%}",
                f"{sum(r['perfect'] for r in rs)}/{len(rs)}",
                f"{statistics.fmean(r['direct_appearance'] for r in rs):.1%}",
                f"{statistics.median(r['seconds'] for r in rs):.2f}",
                *[f"{statistics.fmean(r.get(k, 0) for r in rs):.1f}"
                  for k in INTERACTION_COUNTS],
            )
        summary[m] = {
            "direct": statistics.fmean(r["direct"] for r in mine),
            "neighbor": statistics.fmean(r["neighbor"] for r in mine),
            "perfect": sum(bool(r["perfect"]) for r in mine),
            # Secondary (metrics.appearance_direct): pixel-identical pieces count as right.
            "direct_appearance": statistics.fmean(r["direct_appearance"] for r in mine),
            "perfect_appearance": sum(r["direct_appearance"] == 1.0 for r in mine),
            "runs": len(mine),
            "seconds": statistics.median(r["seconds"] for r in mine),
            **{k: statistics.fmean(r.get(k, 0) for r in mine) for k in INTERACTION_COUNTS},
        }
        s = summary[m]
        table.add_row(
            m,
            "[bold]mean[/bold]",
            "",
            f"{s['direct']:.1%}",
            f"{s['neighbor']:.1%}",
            f"{s['perfect']}/{s['runs']}",
            f"{s['direct_appearance']:.1%}",
            f"{s['seconds']:.2f}",
            *[f"{s[k]:.1f}" for k in INTERACTION_COUNTS],
            end_section=True,
        )
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print_table(table)
    typer.echo(f"peak resident memory of this process: {peak_mib:.0f} MiB")
    if json_path is not None:
        _write_json(
            json_path,
            {
                "results": results,
                "summary": summary,
                "peak_rss_mib": peak_mib,
                "asking": agent,
                "argv": sys.argv[1:],
            },
        )
