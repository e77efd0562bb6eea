"""`jisa slam run` and `jisa bench slam`: bad arguments are refused with one line, before
the filter runs; a short run writes the figures and the map it was asked for."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from coordinator.cli.app import app

runner = CliRunner()


@pytest.mark.parametrize(("args", "message"), [
    (["slam", "run", "--scenario", "arena", "--seed", "-1"], "must be >= 0"),
    (["slam", "run", "--scenario", "arena", "--map", "{dir}"], "is a directory"),
    (["slam", "run", "--scenario", "arena", "--map", "{dir}/map.txt"], "no image format"),
    (["slam", "run", "--scenario", "arena", "--json", "{dir}"], "is a directory"),
    (["slam", "run", "--scenario", "arena", "--json", "{file}/x.json"], "cannot write it"),
    (["slam", "run", "{dir}"], "is a directory; give a CARMEN log"),
    (["slam", "run", "{dir}/nope.log"], "no such log file"),
    (["bench", "slam", "--mode", "autonomous", "--particles", "0"], "positive integers"),
    (["bench", "slam", "--speed-particles", "0"], "positive integers"),
    (["bench", "slam", "--json", "{dir}"], "is a directory"),
    (["bench", "slam", "--log", "{dir}/nope.log"], "no such log file"),
])
def test_bad_arguments_are_refused_before_the_run(tmp_path: Path, args: list[str],
                                                  message: str) -> None:
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    args = [a.format(dir=tmp_path, file=a_file) for a in args]
    res = runner.invoke(app, args)
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    assert res.exit_code == 2 and message in res.stderr, res.output
    assert list(tmp_path.iterdir()) == [a_file]  # nothing written, no probe left behind


def test_a_short_run_writes_its_figures_and_map(tmp_path: Path) -> None:
    figures, png = tmp_path / "out" / "f.json", tmp_path / "out" / "map.png"
    res = runner.invoke(app, ["slam", "run", "--scenario", "arena", "--particles", "3",
                              "--max-scans", "8", "--json", str(figures), "--map", str(png)])
    assert res.exit_code == 0, res.output
    assert json.loads(figures.read_text())["scans"] == 8
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_a_file_that_is_no_carmen_log_is_named_in_one_line(tmp_path: Path) -> None:
    notes = tmp_path / "notes.txt"
    notes.write_text("these are my notes\n")
    res = runner.invoke(app, ["slam", "run", str(notes)])
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines() == [
        f"error: {notes}: the log has no laser scans (FLASER or ROBOTLASER1 lines)"]


@pytest.mark.parametrize(("args", "message"), [
    (["slam", "run", "--scenario", "arena", "--log-kind", "raw"], "applies to a LOG"),
    (["slam", "run", "{dir}/x.log", "--log-kind", "optimised"], "auto, corrected or raw"),
])
def test_a_bad_log_kind_is_refused(tmp_path: Path, args: list[str], message: str) -> None:
    res = runner.invoke(app, [a.format(dir=tmp_path) for a in args])
    assert res.exit_code == 2 and message in res.stderr, res.output


def _figures(log: Path, kind: str) -> dict[str, Any]:
    out = log.with_suffix(f".{kind}.json")
    res = runner.invoke(app, ["slam", "run", str(log), "--particles", "3", "--log-kind", kind,
                              "--json", str(out)])
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text())  # type: ignore[no-any-return]


def test_the_log_kind_decides_ground_truth_and_odometry(tmp_path: Path) -> None:
    from agents.sim.scenarios import scenario, simulate

    run = simulate(scenario("arena"), "C", seed=0, max_scans=30).subsampled(0.3)
    # Truth in both pose fields (as corrected logs are): auto reads it as corrected.
    same = tmp_path / "same.log"
    same.write_text("\n".join(run.carmen_lines(corrected=True)) + "\n")
    auto, corrected, raw = (_figures(same, k) for k in ("auto", "corrected", "raw"))
    assert auto["corrected"] is corrected["corrected"] is True
    assert auto["ate_rmse_m"] == corrected["ate_rmse_m"]
    assert auto["odom_ate_rmse_m"] > 0  # synthesised, noisy odometry
    # Raw: the logged poses are the odometry, and there is no ground truth to score.
    assert raw["corrected"] is False
    assert "ate_rmse_m" not in raw and raw["scans"] == len(run.scans)
    # Truth in the pose field, the drive's odometry in the other (as a ROBOTLASER1 log's
    # laser pose is offset from its robot pose): auto reads it as raw, and only
    # --log-kind corrected scores it against the truth.
    differ = tmp_path / "differ.log"
    differ.write_text("\n".join(run.carmen_lines(corrected=False)) + "\n")
    auto, corrected = _figures(differ, "auto"), _figures(differ, "corrected")
    assert auto["corrected"] is False and "ate_rmse_m" not in auto
    assert corrected["corrected"] is True and corrected["ate_rmse_m"] >= 0


@pytest.mark.parametrize(("flags", "expected"), [
    ([], {"unbiased_refine": True, "climb_from_odometry": True, "fuse_motion_prior": True,
          "refine_fixed_beams": True, "prior_from_between": True, "line_refine": True,
          "refine_from_start": True}),
    (["--no-from-start"], {"refine_from_start": False, "line_refine": True}),
    (["--no-between-prior"], {"prior_from_between": False, "refine_fixed_beams": True}),
    (["--no-line-refine"], {"line_refine": False, "prior_from_between": True}),
    (["--no-motion-prior"], {"climb_from_odometry": False, "fuse_motion_prior": False,
                             "refine_fixed_beams": True}),
    (["--no-fixed-beams"], {"refine_fixed_beams": False, "climb_from_odometry": True}),
    (["--single-stage"], {"unbiased_refine": False, "climb_from_odometry": True}),
])
def test_the_filter_flags_are_recorded_in_the_figures(tmp_path: Path, flags: list[str],
                                                      expected: dict[str, bool]) -> None:
    """Which filter ran is in the figures (the defaults changed between rounds)."""
    out = tmp_path / "f.json"
    res = runner.invoke(app, ["slam", "run", "--scenario", "arena", "--particles", "3",
                              "--max-scans", "8", "--json", str(out), *flags])
    assert res.exit_code == 0, res.output
    figures = json.loads(out.read_text())
    assert {k: figures[k] for k in expected} == expected
