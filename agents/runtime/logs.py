"""Diagnostics of every jisa process: the standard `logging` module, one logger per
module (`logging.getLogger(__name__)`), records on stderr in one line each:

    2026-12-24T07:34:47.123Z INFO robot agents.runtime.shell: joined session s42

(wall time in UTC, level, the process — the agent's id for a child of `jisa launch`,
else the command —, the logger, the message). A child of the launcher has its stderr in
`logs/<agent>.log` of the run folder, so its records land there.

The level comes from `-v`/`-q` on the command line (`level_of`), else from
`JISA_LOG_LEVEL`; configuring it also writes it to that variable, so every child a
process starts (the launcher's agents and recorder, a replay's live agent) logs at the
same level. Zenoh's own log is set up once per process when it opens the bus
(`init_zenoh_log`) from `RUST_LOG`, as every zenoh program reads it, and is off without
it: zenoh writes its log to stdout, which holds a command's own output (a verdict, a
JSON summary), so it appears only when asked for by name (in a child of the launcher,
stdout is its log file).

Reducers never log (DESIGN rule 1: their outputs are their only effect); the shells,
the recorder, the launcher and the viewer do. Signal handlers do not either: they only
set a flag, and the loop that sees it logs. A handler that takes time (a write to a
slow stderr) can leave the `queue.SimpleQueue.get(timeout=...)` it interrupted waiting
forever (measured: a recorder that never stopped after SIGTERM, on Python 3.11).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

LEVEL_ENV = "JISA_LOG_LEVEL"
"""The level of a process whose command line says nothing (a child inherits it)."""
PROCESS_ENV = "JISA_LOG_PROCESS"
"""The name a process gives itself in its records (the launcher sets it per child)."""
DEFAULT_LEVEL = logging.INFO
_DATE = "%Y-%m-%dT%H:%M:%S"

_zenoh_log_started = False


def level_of(verbose: int, quiet: int) -> int:
    """`-v` one step more (INFO -> DEBUG), `-q` one step less (-q WARNING, -qq ERROR)."""
    level = DEFAULT_LEVEL + 10 * (quiet - verbose)
    return max(logging.DEBUG, min(logging.CRITICAL, level))


def env_level() -> int:
    """The level `JISA_LOG_LEVEL` names (a name, DEBUG, or a number), else the default."""
    given = os.environ.get(LEVEL_ENV, "").strip().upper()
    if given.isdigit():
        return int(given)
    level = logging.getLevelName(given) if given else DEFAULT_LEVEL
    return level if isinstance(level, int) else DEFAULT_LEVEL


class _Stderr(logging.StreamHandler[TextIO]):
    """Writes to whatever `sys.stderr` is when a record comes: a live progress display
    (rich) or a test runner may have replaced it since the handler was made."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stderr
        super().emit(record)


class _Handler(_Stderr):
    """The one handler `configure` installs (found again by its type, never doubled)."""


def configure(level: int | None = None, process: str | None = None) -> int:
    """Send the records of every logger to stderr at `level` (None: `env_level()`),
    named `process` (`JISA_LOG_PROCESS` wins: the launcher's name for its child), and
    hand the level on to child processes. Returns the level. Safe to call again."""
    if level is None:
        level = env_level()
    name = os.environ.get(PROCESS_ENV) or process or "jisa"
    fmt = logging.Formatter(
        f"%(asctime)s.%(msecs)03dZ %(levelname)s {name.replace('%', '%%')} "
        "%(name)s: %(message)s", _DATE)
    fmt.converter = time.gmtime
    root = logging.getLogger()
    handler = next((h for h in root.handlers if isinstance(h, _Handler)), None)
    if handler is None:
        handler = _Handler()
        root.addHandler(handler)
    handler.setFormatter(fmt)
    root.setLevel(level)
    os.environ[LEVEL_ENV] = logging.getLevelName(level)
    return level


@contextlib.contextmanager
def also_to_file(path: Path) -> Iterator[None]:
    """While the block runs, this process's records also go to `path` (the launcher's
    own `logs/launcher.log` beside its children's), in the same format and level."""
    root = logging.getLogger()
    ours = next((h for h in root.handlers if isinstance(h, _Handler)), None)
    path.parent.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(path, encoding="utf-8")
    if ours is not None and ours.formatter is not None:
        handler.setFormatter(ours.formatter)
    root.addHandler(handler)
    try:
        yield
    finally:
        root.removeHandler(handler)
        handler.close()


def name_process(name: str) -> None:
    """Name this process's records `name` (an agent's id: `jisa agent --id robot1` run by
    hand), at the level already set; the launcher's name for a child still wins."""
    configure(logging.getLogger().level, name)


ZENOH_DEFAULT = "off"
"""Zenoh's log filter when `RUST_LOG` is unset."""


def init_zenoh_log() -> None:
    """Start zenoh's log once per process, before its first session: `RUST_LOG` if set
    (e.g. `RUST_LOG=debug`, `RUST_LOG=zenoh::net=trace`), else `ZENOH_DEFAULT`."""
    global _zenoh_log_started
    if _zenoh_log_started:
        return
    import zenoh

    _zenoh_log_started = True
    zenoh.init_log_from_env_or(ZENOH_DEFAULT)
