"""Benchmark runs compared seed by seed (coordinator.session.run_comparison)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from coordinator.session.run_comparison import load_runs, paired_differences


def _runs(log: str, ates: dict[int, float]) -> list[dict[str, object]]:
    return [{"log": log, "noise_seed": s, "ate_rmse_m": a} for s, a in ates.items()]


def test_paired_differences_pair_by_seed_and_give_the_standard_error() -> None:
    base = _runs("corridors-180", {0: 0.10, 1: 0.20, 2: 0.30}) + _runs("loop-180", {0: 0.05})
    # The variant is 1 cm better on every seed (and ran one seed the baseline lacks).
    variant = _runs("corridors-180", {0: 0.09, 1: 0.19, 2: 0.29, 3: 0.5})
    (p,) = paired_differences(variant, base)
    assert (p.log, p.pairs, p.lower, p.higher) == ("corridors-180", 3, 3, 0)
    assert p.mean == pytest.approx(-0.01)
    assert p.standard_error == pytest.approx(0.0, abs=1e-12)  # the same on every seed
    # A spread difference: the standard error is the differences' sd over sqrt(n).
    mixed = _runs("corridors-180", {0: 0.13, 1: 0.18, 2: 0.30})
    (q,) = paired_differences(mixed, base)
    assert q.mean == pytest.approx(0.01 / 3) and (q.lower, q.higher) == (1, 1)
    sd = math.sqrt(sum((d - 0.01 / 3) ** 2 for d in (0.03, -0.02, 0.0)) / 2)
    assert q.standard_error == pytest.approx(sd / math.sqrt(3))
    assert f"+0.0033 +- {sd / math.sqrt(3):.4f} against the baseline over 3 seeds" in q.line()
    # No seed in common, or a figure missing: that log is left out.
    assert paired_differences(_runs("loop-180", {7: 0.1}), base) == []
    assert paired_differences(variant, base, "rpe10_trans_m") == []
    (one,) = paired_differences(_runs("loop-180", {0: 0.06}), base)
    assert one.standard_error is None and one.mean == pytest.approx(0.01)


def test_load_runs_reads_a_result_file_and_refuses_anything_else(tmp_path: Path) -> None:
    good = tmp_path / "runs.json"
    good.write_text(json.dumps({"particles": 30, "runs": _runs("loop-180", {0: 0.05})}))
    assert load_runs(good)[0]["noise_seed"] == 0
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(_runs("loop-180", {1: 0.05})))
    assert load_runs(bare)[0]["noise_seed"] == 1
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"logs": {"loop-180": {}}}))
    with pytest.raises(ValueError, match="holds no benchmark runs"):
        load_runs(other)
    broken = tmp_path / "broken.json"
    broken.write_text('{"runs": [')
    with pytest.raises(ValueError, match="is not JSON"):
        load_runs(broken)
    with pytest.raises(ValueError, match="cannot read"):
        load_runs(tmp_path / "missing.json")
