"""Two sets of SLAM benchmark runs compared seed by seed.

A filter variant and the default, run on the same logs with the same noise seeds, differ
by the variant and by nothing else, so their difference is best read pair by pair: per
log, the mean of (variant - baseline) over the noise seeds both have, with its standard
error. On the corridor stand-ins the ATE's spread between seeds is several times the
effect of most variants; the pairing is what lets twelve seeds tell a change of a
hundredth of a metre from chance, or say that they cannot
(docs/results/slam-heading-drift.md, "How much twelve seeds can tell")."""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Paired:
    """Variant minus baseline over the noise seeds both ran, for one log and figure."""

    log: str
    figure: str
    pairs: int
    mean: float
    standard_error: float | None  # None with one pair
    lower: int  # seeds where the variant's figure is below the baseline's
    higher: int

    def line(self) -> str:
        se = f" +- {self.standard_error:.4f}" if self.standard_error is not None else ""
        return (f"{self.log}: {self.figure} {self.mean:+.4f}{se} against the baseline over "
                f"{self.pairs} seeds (lower on {self.lower}, higher on {self.higher})")


def load_runs(path: Path) -> list[dict[str, Any]]:
    """The runs of a `benchmarks/slam_logs.py` result file (its `runs`, or a bare list of
    them); ValueError, in one line, for anything else."""
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not JSON: {exc.msg} at line {exc.lineno}") from None
    runs = data.get("runs") if isinstance(data, dict) else data
    if not isinstance(runs, list) or not all(
            isinstance(r, dict) and "log" in r and "noise_seed" in r for r in runs):
        raise ValueError(f"{path} holds no benchmark runs (a list of runs, each with "
                         f"'log' and 'noise_seed')")
    return runs


def paired_differences(runs: Sequence[Mapping[str, Any]],
                       baseline: Sequence[Mapping[str, Any]],
                       figure: str = "ate_rmse_m") -> list[Paired]:
    """Per log of `runs` (in their order), `figure` minus the baseline's on the same noise
    seed; logs with no seed in common are left out."""
    base = {(r["log"], r["noise_seed"]): r.get(figure) for r in baseline}
    out: list[Paired] = []
    for log in dict.fromkeys(r["log"] for r in runs):
        d = [float(r[figure]) - float(b) for r in runs if r["log"] == log
             and r.get(figure) is not None
             and (b := base.get((log, r["noise_seed"]))) is not None]
        if not d:
            continue
        se = statistics.stdev(d) / math.sqrt(len(d)) if len(d) > 1 else None
        out.append(Paired(log, figure, len(d), statistics.fmean(d), se,
                          sum(x < 0 for x in d), sum(x > 0 for x in d)))
    return out
