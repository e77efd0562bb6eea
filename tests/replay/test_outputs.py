"""The commands that read a recording refuse an output they cannot write, or one on a
virtual file system, with one line before the work; `-o` and `--out` are the same
option; a recording that holds no event is refused, not shown as empty tables."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.cli_runs import GOLDEN_LOAD as LOAD
from tests.cli_runs import run_cli as _run


@pytest.mark.parametrize(("args", "message"), [
    (["inspect", str(LOAD), "-o", "/proc/x"], "--out /proc/x: cannot write there: /proc is "
     "a virtual file system"),
    (["inspect", str(LOAD), "--out", "/proc"], "--out /proc: cannot write there: /proc is "
     "a virtual file system"),
    (["inspect", str(LOAD), "-o", "/sys/x"], "cannot write there: /sys is a virtual file "
     "system"),
    (["inspect", str(LOAD), "-o", "/dev/null"], "cannot write there: it is a device"),
    (["view", str(LOAD), "-o", "/proc/x.rrd"], "-o /proc/x.rrd: cannot write there"),
    (["recover", str(LOAD), "-o", "/proc/x.mcap"], "-o /proc/x.mcap: cannot write there"),
    (["replay", str(LOAD), "--verify", "--json", "/proc/x.json"], "cannot write there"),
])
def test_an_output_on_a_virtual_file_system_is_refused(args: list[str], message: str) -> None:
    if not Path("/proc/self/mounts").exists():
        pytest.skip("no mount table to tell a virtual file system by")
    code, err = _run(*args)
    assert code == 2 and message in err, err
    assert len(err.strip().splitlines()) == 1, err


def test_inspect_takes_o_as_well_as_out(tmp_path: Path) -> None:
    for flag in ("-o", "--out"):
        out = tmp_path / flag.strip("-")
        code, err = _run("inspect", str(LOAD), flag, str(out))
        assert code == 0, err
        assert (out / "summary.json").is_file()


def test_an_unwritable_output_directory_names_the_problem(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    code, err = _run("inspect", str(LOAD), "-o", str(blocker / "sub"))
    assert code == 2 and f"--out {blocker / 'sub'}: cannot write there: " in err, err


@pytest.mark.parametrize("command", [["inspect"], ["replay", "--verify"],
                                     ["replay", "--publish", "--rate", "0"], ["view", "-o"]])
def test_a_recording_cut_before_its_first_chunk_is_refused(tmp_path: Path,
                                                           command: list[str]) -> None:
    cut = tmp_path / "cut30.mcap"
    cut.write_bytes(LOAD.read_bytes()[:30])
    args = [command[0], str(cut), *command[1:]]
    if command[-1] == "-o":
        args.append(str(tmp_path / "out.rrd"))
    code, err = _run(*args)
    assert code == 1 and "holds no event (it ends early: cut at byte 30" in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out.rrd").exists()
