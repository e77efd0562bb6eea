"""Sweeps (coordinator/session/sweep.py): a grid run as Ray tasks on a real local Ray
gives the local run's figures, in cell order; a failing cell is reported with its
error; without Ray, `--cluster ray` is one line that says how to install it."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from coordinator.session.slam_experiment import GridCell, run_grid_cell
from coordinator.session.sweep import CellFailure, CellsFailed, run_cells

ROOT = Path(__file__).resolve().parents[2]
#: Figures a run measures rather than computes: they differ between any two runs.
MEASURED = {"seconds", "scans_per_s", "updates_per_s", "peak_rss_mib"}
#: A few tiny cells of the paper's grid (seconds each), two worlds, two sets, two seeds.
CELLS = [GridCell("loop", "A", 0, 3, max_scans=25), GridCell("loop", "C", 1, 4, max_scans=25),
         GridCell("arena", "B", 0, 3, max_scans=25), GridCell("arena", "C", 2, 5, max_scans=25)]


def _computed(figures: dict[str, Any] | None) -> dict[str, Any]:
    assert figures is not None
    return {k: v for k, v in figures.items() if k not in MEASURED}


def test_a_grid_on_a_local_ray_equals_the_local_run(monkeypatch: pytest.MonkeyPatch) -> None:
    ray = pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # this test starts its own Ray
    local = run_cells(run_grid_cell, CELLS)
    # A cell that raises on its worker sits between the good ones.
    bad = GridCell("loop", "Z", 0, 3, max_scans=25)
    cells = [*CELLS[:2], bad, *CELLS[2:]]
    seen: list[tuple[int, int]] = []

    def on_cell(i: int, outcome: Any, done: int, total: int) -> None:
        assert total == len(cells)
        assert isinstance(outcome, CellFailure) == (i == 2)
        seen.append((i, done))

    with pytest.raises(CellsFailed) as failed:
        run_cells(run_grid_cell, cells, "ray", on_cell, num_cpus=2)
    (failure,) = failed.value.failures
    assert failure.index == 2
    assert failure.cell == "loop set Z N=3 seed 0"
    assert failure.error == "ValueError: unknown laser range set 'Z'"
    assert "ValueError" in failure.detail  # the worker's traceback
    results = failed.value.results
    assert results[2] is None
    # In the order of the cells, whatever order they finished in, and equal to the
    # local run's figures but for the timings.
    assert [_computed(r) for r in results[:2] + results[3:]] == [_computed(r) for r in local]
    assert [r["digest"] for r in local] != [local[0]["digest"]] * len(local)  # not trivial
    assert sorted(i for i, _ in seen) == list(range(len(cells)))
    assert [d for _, d in seen] == list(range(1, len(cells) + 1))
    assert not ray.is_initialized()  # the Ray the sweep started is stopped


def test_without_ray_the_cluster_flag_is_one_line() -> None:
    """`--cluster ray` with Ray not importable: exit 2 and one line naming the extra,
    before any work. (The import is made to fail in the child: no Ray is faked.)"""
    code = ("import sys; sys.modules['ray'] = None; sys.argv = ['jisa'] + sys.argv[1:]; "
            "from coordinator.cli.app import main; main()")
    for argv in (["bench", "slam", "--cluster", "ray"],
                 ["bench", "puzzle", "skimage:camera", "--cluster", "ray"],
                 ["bench", "slam", "--cluster", "dask"]):
        done = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True,
                              text=True, timeout=60, cwd=ROOT,
                              env={**os.environ, "NO_COLOR": "1"}, check=False)
        assert done.returncode == 2, done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1, done.stderr
        if "dask" in argv:
            assert lines[0] == "error: --cluster must be one of local, ray, not 'dask'"
        else:
            assert lines[0].startswith("error: --cluster ray needs Ray")
            assert "pip install 'jisa[cluster]'" in lines[0]


def test_only_the_sweep_module_imports_ray() -> None:
    importers = []
    for pkg in ("agents", "bus_schema", "coordinator", "recorder", "viewer"):
        for path in (ROOT / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                if any(n == "ray" or n.startswith("ray.") for n in names):
                    importers.append(path.relative_to(ROOT).as_posix())
    assert importers == ["coordinator/session/sweep.py"]
