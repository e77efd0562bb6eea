"""Rewriting a recording with one change, to prove that verification can fail."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from bus_schema import Envelope, decode_header, encode
from recorder.mcap_store import McapStore
from recorder.reader import iter_recorded


def rewrite(src: Path, dst: Path, change: Callable[[Envelope], Envelope | None]) -> int:
    """Copy `src` to `dst`, passing every event through `change` (None drops it).
    Returns how many events were changed or dropped."""
    changed = 0
    with open(dst, "wb") as f:
        store = McapStore(f)
        for r in iter_recorded(src):
            new = change(r.envelope)
            if new is None:
                changed += 1
                continue
            data = r.data if new is r.envelope else encode(new)
            changed += new is not r.envelope
            store.write(r.topic, decode_header(data), data, r.log_time_ns)
        store.finish()
    return changed
