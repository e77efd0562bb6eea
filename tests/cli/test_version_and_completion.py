"""`jisa --version` and shell completion, as the command-line neighbours have them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from coordinator.cli.app import app

runner = CliRunner()


def test_version_prints_the_package_and_the_code_version() -> None:
    from agents.runtime.version import code_version

    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0
    assert res.stdout.startswith("jisa ") and f"(code {code_version()})" in res.stdout


def test_the_completion_script_for_bash() -> None:
    jisa = Path(sys.executable).with_name("jisa")  # the installed command's name counts
    done = subprocess.run([str(jisa), "--show-completion", "bash"], capture_output=True,
                          text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert "_jisa_completion" in done.stdout and "complete " in done.stdout
