"""Sweeps: one pure cell function mapped over a benchmark grid's cells, here or on Ray.

Theory of operation. A grid (`jisa bench slam`, `jisa bench puzzle`, the loop grid of
`benchmarks/slam_jisa.py`) is a list of cells; each cell is plain data (a laser set, a
particle count, a seed, ...) and its result is a pure function of it: the reducers draw
their randomness from the cell's seed and read no clock (DESIGN rule 1), so a cell
computes the same figures wherever it runs. `run_cells` maps the function over the
cells:

- ``local`` (the default) calls it on each cell in turn in this process, in the grid's
  order, and lets a cell's exception end the sweep, as the grids always did;
- ``ray`` submits every cell as a Ray task (one CPU each), collects the results as they
  finish, and returns them in the order of the cells, not of completion. A cell that
  raises, or whose worker dies, becomes a `CellFailure` with its error; the others
  still finish, and `CellsFailed` then carries both.

Ray is an optional extra (``pip install 'jisa[cluster]'``) and this is the only module
that imports it. With ``RAY_ADDRESS`` set, the sweep joins that cluster; otherwise it
starts a local Ray for the run and stops it afterwards.

A worker answers with the fingerprint of the code and the numeric libraries it ran
(`environment`); a cell computed by other code, or other library versions, than this
process runs is a failure, not a result, since its figures could differ from a local
run's.
"""

from __future__ import annotations

import os
import platform
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import metadata
from typing import Any, Generic, TypeVar

from agents.runtime.version import code_version

C = TypeVar("C")
R = TypeVar("R")

#: Where a sweep's cells run: ``local`` (this process, in order) or ``ray``.
CLUSTERS = ("local", "ray")
#: Ray releases change their API between minors; pyproject.toml pins the same range.
RAY_REQUIREMENT = "ray>=2.61,<2.62"
INSTALL_HINT = ("--cluster ray needs Ray, an optional extra: pip install 'jisa[cluster]' "
                f"(or pip install '{RAY_REQUIREMENT}')")
#: The libraries a cell's figures depend on beyond our own code (their kernels decide
#: the last bits of a float): a worker must run the same versions.
NUMERIC_LIBRARIES = ("numpy", "scipy", "numba", "opencv-python-headless", "scikit-image")
#: The Ray setting of its workers' niceness (a system config read from the environment).
NICENESS_ENV = "RAY_worker_niceness"


class SweepError(Exception):
    """A sweep could not run, or some of its cells failed."""


class ClusterUnavailable(SweepError):
    """The cluster asked for cannot be used here (Ray not installed, unknown name)."""


@dataclass(frozen=True)
class CellFailure:
    """A cell that raised on its worker (or lost its worker): which, and why."""

    index: int
    cell: str
    error: str
    detail: str = ""

    def __str__(self) -> str:
        return f"cell {self.index + 1} ({self.cell}): {self.error}"


class CellsFailed(SweepError, Generic[R]):
    """Some cells failed; `results` holds every cell's result in cell order (None where
    it failed) and `failures` the failed ones, in cell order."""

    def __init__(self, failures: Sequence[CellFailure], results: Sequence[R | None]):
        self.failures = tuple(failures)
        self.results = list(results)
        lines = "\n".join(f"  {f}" for f in self.failures)
        super().__init__(f"{len(self.failures)} of {len(self.results)} cells failed:\n"
                         f"{lines}")


#: Called once per finished cell: (cell index, its result or failure, cells done, total).
OnCell = Callable[[int, Any, int, int], None]


def check_cluster(cluster: str) -> None:
    """Refuse an unknown cluster, or ``ray`` without Ray installed, before any work."""
    if cluster not in CLUSTERS:
        raise ClusterUnavailable(f"--cluster must be one of {', '.join(CLUSTERS)}, "
                                 f"not {cluster!r}")
    if cluster == "ray":
        _import_ray()


def _import_ray() -> Any:
    try:
        import ray  # type: ignore[import-untyped,unused-ignore]
    except ImportError:
        raise ClusterUnavailable(INSTALL_HINT) from None
    return ray


@cache
def environment() -> dict[str, str]:
    """What decides a cell's figures besides the cell: our code (the hash `agent.hello`
    records), Python and the numeric libraries' versions."""
    env = {"jisa": code_version(), "python": platform.python_version()}
    for name in NUMERIC_LIBRARIES:
        try:
            env[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            env[name] = "absent"
    return env


def _describe(cell: object) -> str:
    text = str(cell)
    return text if len(text) <= 160 else text[:157] + "..."


def run_cells(fn: Callable[[C], R], cells: Sequence[C], cluster: str = "local",
              on_cell: OnCell | None = None, num_cpus: int | None = None,
              describe: Callable[[C], str] = _describe) -> list[R]:
    """`fn` over `cells`, results in the order of the cells. `fn` must be a module-level
    function (a Ray worker imports it by name) and each cell picklable plain data.
    `num_cpus`: the CPUs of a local Ray started for this sweep (default: all); ignored
    when joining a cluster (``RAY_ADDRESS``) or a Ray this process already started."""
    check_cluster(cluster)
    if cluster == "local":
        results: list[R] = []
        for i, cell in enumerate(cells):
            results.append(fn(cell))
            if on_cell is not None:
                on_cell(i, results[-1], i + 1, len(cells))
        return results
    return _run_on_ray(fn, list(cells), on_cell, num_cpus, describe)


def _cell_on_worker(fn: Callable[[C], R], cell: C) -> tuple[dict[str, str], R]:
    """The Ray task: the cell's result, with the environment that computed it."""
    return environment(), fn(cell)


def _run_on_ray(fn: Callable[[C], R], cells: list[C], on_cell: OnCell | None,
                num_cpus: int | None, describe: Callable[[C], str]) -> list[R]:
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        address = os.environ.get("RAY_ADDRESS") or None
        # Ray runs its workers at niceness 15, to keep its own daemons responsive: on a
        # machine with other work the cells then get a fraction of the CPU that the
        # local run gets (measured: 3 to 5 times slower per cell). A Ray started for the
        # sweep runs them at the caller's own priority instead (so `nice jisa bench`
        # still means what it says); a RAY_worker_niceness of the user's wins.
        niceness_set = address is None and NICENESS_ENV not in os.environ
        if niceness_set:
            os.environ[NICENESS_ENV] = "0"
        try:
            # The dashboard is a web server no sweep needs; a local Ray gets `num_cpus`.
            ray.init(address=address, include_dashboard=False, logging_level="WARNING",
                     **({} if address or num_cpus is None else {"num_cpus": num_cpus}))
        except Exception as exc:  # Ray's own errors vary by cause: say which cluster
            where = f"the cluster at RAY_ADDRESS={address}" if address else "a local Ray"
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ClusterUnavailable(f"could not start or join {where}: {first}") from None
        finally:
            if niceness_set:  # read by the Ray daemons at their start: not needed after
                del os.environ[NICENESS_ENV]
    try:
        # One CPU per cell. A worker lost with its node reruns its cell (a cell is
        # deterministic, so the rerun gives the same result); an exception raised by
        # the cell is not retried: it would raise again.
        task = ray.remote(_cell_on_worker).options(num_cpus=1, max_retries=3)
        fn_ref = ray.put(fn)
        pending = {task.remote(fn_ref, cell): i for i, cell in enumerate(cells)}
        outcomes: list[Any] = [None] * len(cells)
        failures: list[CellFailure] = []
        ours = environment()
        done = 0
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    i = pending.pop(ref)
                    outcome: Any
                    try:
                        theirs, outcome = ray.get(ref)
                    except Exception as exc:  # the cell's error, or its worker's loss
                        outcome = _failure(ray, i, describe(cells[i]), exc)
                    else:
                        if theirs != ours:
                            outcome = CellFailure(i, describe(cells[i]), _mismatch(ours,
                                                                                    theirs))
                    if isinstance(outcome, CellFailure):
                        failures.append(outcome)
                    else:
                        outcomes[i] = outcome
                    done += 1
                    if on_cell is not None:
                        on_cell(i, outcome, done, len(cells))
        except BaseException:
            for ref in pending:  # interrupted: leave no cell running on the cluster
                ray.cancel(ref, force=True)
            raise
        if failures:
            raise CellsFailed(sorted(failures, key=lambda f: f.index), outcomes)
        return outcomes
    finally:
        if started:
            ray.shutdown()


def _failure(ray: Any, index: int, cell: str, exc: Exception) -> CellFailure:
    """A cell's exception as its error line and the worker's traceback."""
    cause: BaseException = exc
    if isinstance(exc, ray.exceptions.RayTaskError) and exc.cause is not None:
        cause = exc.cause
    first = str(cause).strip().splitlines()
    error = f"{type(cause).__name__}: {first[0]}" if first else type(cause).__name__
    return CellFailure(index, cell, error,
                       str(exc) if cause is not exc else traceback.format_exc())


def _mismatch(ours: dict[str, str], theirs: dict[str, str]) -> str:
    differ = sorted(k for k in ours.keys() | theirs.keys() if ours.get(k) != theirs.get(k))
    what = ", ".join(f"{k} {theirs.get(k, 'absent')} (here {ours.get(k, 'absent')})"
                     for k in differ)
    return (f"the worker runs other code or libraries: {what}; install this checkout "
            "and the same versions on the cluster's nodes")
