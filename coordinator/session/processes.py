"""Child processes of a session: start each agent as its own OS process, know when one
died and why, and leave no orphans behind in any case (the children ask the kernel to
kill them if the launcher dies, and `stop_all` escalates SIGTERM -> SIGKILL)."""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from agents.runtime.bus import BusConfig, open_session
from agents.runtime.logs import PROCESS_ENV

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    # Linux: deliver SIGKILL to this child when the launcher goes away, even by kill -9.
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def cli_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "coordinator.cli.app", *args]


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen[bytes] | None = None
    exit_code: int | None = None
    stopped_by_us: bool = False
    started_ns: int = field(default_factory=time.monotonic_ns)
    env: dict[str, str] = field(default_factory=dict)
    """Environment variables added to the launcher's (e.g. the path of the child's bus
    credentials: a file, so that no password is in its argument list)."""

    def start(self) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        log_file = open(self.log_path, "wb")  # noqa: SIM115 - the child owns it
        try:
            self.proc = subprocess.Popen(
                self.argv, stdout=log_file, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
                # The child's records name it (agents.runtime.logs); its level is the
                # launcher's, through JISA_LOG_LEVEL in os.environ.
                env={**os.environ, PROCESS_ENV: self.name, **self.env,
                     "PYTHONUNBUFFERED": "1"},
            )
        finally:
            log_file.close()
        log.debug("started %s (pid %d): %s; its log: %s", self.name, self.proc.pid,
                  " ".join(self.argv[1:]), self.log_path)

    def poll(self) -> int | None:
        if self.proc is not None and self.exit_code is None:
            self.exit_code = self.proc.poll()
        return self.exit_code

    def log_tail(self, lines: int = 12) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        return "\n".join(text.strip().splitlines()[-lines:])

    def describe_death(self) -> str:
        code = self.exit_code
        how = (f"killed by signal {signal.Signals(-code).name}" if code is not None and code < 0
               else f"exited with code {code}")
        tail = self.log_tail()
        return f"{self.name} {how}" + (f":\n{tail}" if tail else "")


def stop_all(children: Sequence[Child], timeout_s: float = 20.0) -> None:
    """SIGTERM every live child; ask again (SIGTERM, then SIGINT) if it has not gone after
    a quarter of the time; at the end have it dump its stacks into its log, and
    SIGKILL it."""
    for c in children:
        c.stopped_by_us = True  # asked to stop (by the bus or now): not a death
    live = [c for c in children if c.proc is not None and c.poll() is None]
    for c in live:
        assert c.proc is not None
        c.proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    nudge = time.monotonic() + timeout_s / 4
    for c in live:
        assert c.proc is not None
        try:
            c.proc.wait(max(0.0, nudge - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.info("%s has not stopped after SIGTERM: asking again", c.name)
            for sig in (signal.SIGTERM, signal.SIGINT):
                c.proc.send_signal(sig)
                time.sleep(0.05)
            try:
                c.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                # Ask for a stack dump into its log first (see `jisa agent`), then kill.
                log.warning("%s (pid %d) still running after %.0f s: killing it (its "
                            "stacks are in %s)", c.name, c.proc.pid, timeout_s, c.log_path)
                c.proc.send_signal(signal.SIGUSR1)
                time.sleep(0.5)
                c.proc.kill()
                c.proc.wait()
        c.poll()


def free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


#: Ports a hub tries before it gives up (see `open_hub`).
PORT_ATTEMPTS = 5


def open_hub(bus_at: Callable[[str], BusConfig]) -> tuple[str, zenoh.Session]:
    """A session's hub listening on a free loopback port, and its endpoint. `free_port`
    offers a port that is free only until someone binds it: a port taken in between
    (sessions starting at once on one machine, as a sweep's cells on a worker node do)
    is chosen again, up to PORT_ATTEMPTS times; any other Zenoh error is raised."""
    for attempt in range(1, PORT_ATTEMPTS + 1):
        hub = f"tcp/127.0.0.1:{free_port()}"
        try:
            return hub, open_session(bus_at(hub))
        except zenoh.ZError as exc:
            if "Address already in use" not in str(exc) or attempt == PORT_ATTEMPTS:
                raise
    raise AssertionError("unreachable: the last attempt returns or raises")
