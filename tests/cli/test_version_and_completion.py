"""`jisa --version` and shell completion, as the command-line neighbours have them."""

from __future__ import annotations

import os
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
    # Typer takes the shell from the parent process unless told not to guess (then
    # --show-completion takes the shell's name): the test must not depend on whether
    # `make test` was started from bash, sh or zsh.
    done = subprocess.run([str(jisa), "--show-completion", "bash"], capture_output=True,
                          text=True, timeout=60, check=False,
                          env={**os.environ, "_TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION": "1"})
    assert done.returncode == 0, done.stderr
    assert "_jisa_completion" in done.stdout and "complete " in done.stdout
