"""Every command that writes a file or a folder takes it as `-o`/`--out` (commands whose
only output is their figures keep `--json` as a third spelling of the same option)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.cli_runs import GOLDEN_LOAD as GOLDEN
from tests.cli_runs import run_cli as _run


# Each command is given an output it cannot write: the refusal (exit 2, before any work)
# shows that `-o` reached the output's check, under both spellings.
@pytest.mark.parametrize("flag", ["-o", "--out"])
@pytest.mark.parametrize(("args", "target", "message"), [
    (["launch", "--scenario", "load"], "{file}", "exists and is not a directory"),
    (["record", "--session", "s"], "{file}/r.mcap", "--out"),
    (["bench", "bus"], "{file}", "exists and is not a directory"),
    (["bench", "puzzle", "--skimage"], "{dir}", "is a directory"),
    (["bench", "slam"], "{dir}", "is a directory"),
    (["puzzle", "solve", "skimage:astronaut"], "{dir}/x.txt", "x.txt"),
    (["slam", "run", "--scenario", "arena"], "{dir}", "is a directory"),
    (["replay", str(GOLDEN), "--verify"], "{dir}", "is a directory"),
    (["info", str(GOLDEN)], "{dir}", "is a directory"),
    (["inspect", str(GOLDEN)], "{file}", "exists and is not a directory"),
])
def test_every_writer_takes_o_and_out(tmp_path: Path, flag: str, args: list[str],
                                      target: str, message: str) -> None:
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    out = target.format(dir=tmp_path, file=a_file)
    code, err = _run(*args, flag, out)
    assert code == 2 and message in err, err


def test_o_writes_where_it_says(tmp_path: Path) -> None:
    """`-o` is the option that writes, not only the one that is checked."""
    out = tmp_path / "info.json"
    code, _ = _run("info", str(GOLDEN), "-o", str(out))
    assert code == 0 and json.loads(out.read_text())["messages"] > 0
    report = tmp_path / "verify.json"
    code, _ = _run("replay", str(GOLDEN), "--verify", "-o", str(report))
    assert code == 0 and json.loads(report.read_text())["ok"] is True
