"""What the browser tests share: the system Chromium, where screenshots go, a scenario
whose supervisor is the console, and a session launched on its own thread."""

from __future__ import annotations

import dataclasses
import os
import shutil
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console

from agents.supervisor.console.server import read_url_from_log
from coordinator.session.launcher import Launcher, LaunchResult
from coordinator.session.plan import Scenario

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

needs_chromium = pytest.mark.skipif(
    shutil.which("chromium") is None and not Path(CHROMIUM).exists(),
    reason="no system Chromium (Debian packages chromium, chromium-driver)")


def artifacts(tmp_path: Path) -> Path:
    """Screenshots go to the test's tmp directory, or to $JISA_CONSOLE_SHOTS if set."""
    out = Path(os.environ.get("JISA_CONSOLE_SHOTS", tmp_path / "artifacts"))
    out.mkdir(parents=True, exist_ok=True)
    return out


def with_console(sc: Scenario, **changes: Any) -> Scenario:
    """The scenario with the console in the seat of its agent `supervisor`."""
    agents = tuple(dataclasses.replace(a, kind="console", config={})
                   if a.agent_id == "supervisor" else a for a in sc.agents)
    return dataclasses.replace(sc, agents=agents, **changes)


class ConsoleSession:
    """`Launcher.run()` on a thread; `url` once the console has printed it."""

    def __init__(self, sc: Scenario, seed: int, out: Path, session: str) -> None:
        self._result: list[LaunchResult] = []
        self._thread = threading.Thread(target=lambda: self._result.append(Launcher(
            sc, seed, out, session, console=Console(quiet=True)).run()), daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 30
        url = None
        while url is None and time.monotonic() < deadline and self._thread.is_alive():
            url = read_url_from_log(out / "logs" / "supervisor.log")
            time.sleep(0.1)
        assert url, "the console did not print its URL"
        self.url: str = url

    def result(self, timeout: float) -> LaunchResult:
        """Wait for the session to end; its result, which must be ok."""
        self._thread.join(timeout=timeout)
        assert self._result and self._result[0].ok, self._result and self._result[0].reason
        return self._result[0]


def next_request(page: Any, seen: set[str], timeout_ms: int) -> tuple[str, str]:
    """Wait for the console's head request to be one not in `seen` and not yet answered;
    add it to `seen` and return (request id, task)."""
    page.wait_for_function(
        "(seen) => { const e = document.querySelector('.request.head');"
        " return e && !seen.includes(e.dataset.requestId)"
        " && !e.textContent.includes('sent:'); }", arg=list(seen), timeout=timeout_ms)
    rid = page.get_attribute(".request.head", "data-request-id")
    task = page.get_attribute(".request.head", "data-task")
    assert rid and task
    seen.add(rid)
    return rid, task
