"""The code version recorded in every `agent.hello`: the package version plus a hash of
the project's source files, so that replay can say up front when a recording was made
by different code."""

from __future__ import annotations

import hashlib
from functools import cache
from importlib import metadata
from pathlib import Path

_PACKAGES = ("agents", "bus_schema", "coordinator", "recorder", "viewer")


@cache
def code_version() -> str:
    try:
        version = metadata.version("jisa")
    except metadata.PackageNotFoundError:
        version = "0+unknown"
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for pkg in _PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode())
            h.update(path.read_bytes())
    return f"{version}+{h.hexdigest()[:12]}"
