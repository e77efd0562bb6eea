"""How long each request waited for the supervisor: a fold of a recording.

A request waits from its arrival at the coordinator (the requester's `help.request`)
to the coordinator closing it (passing on the answer, or applying the no-response
strategy with a decision). A re-request keeps it waiting; a request still open when the
recording ends waits until its last event. Times are simulated seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from bus_schema import Envelope
from bus_schema.events import COORDINATOR, HelpRequest, HelpResponse, HelpTimeout


def union_ns(spans: Sequence[tuple[int, int]]) -> int:
    """Length of the union of the time spans (overlaps counted once)."""
    total, end = 0, None
    for a, b in sorted(spans):
        if end is None or a > end:
            total, end = total + (b - a), b
        elif b > end:
            total, end = total + (b - end), b
    return total



def supervisor_busy_s(events: Sequence[Envelope], requesters: Sequence[str]) -> float:
    """Simulated seconds during which a request of one of `requesters` was before the
    supervisor: from the coordinator's first offer to its close (or the end), the
    union over the requests (overlaps counted once)."""
    offered: dict[str, int] = {}
    spans: list[tuple[int, int]] = []
    mine: set[str] = set()
    end_ns = max((e.stamp_ns for e in events), default=0)
    for e in events:
        b = e.body
        if isinstance(b, HelpRequest):
            if e.source in requesters:
                mine.add(b.request_id)
            elif e.source == COORDINATOR and b.request_id in mine:
                offered.setdefault(b.request_id, e.stamp_ns)
        elif e.source == COORDINATOR and isinstance(b, HelpResponse | HelpTimeout) and \
                b.request_id in offered and not (isinstance(b, HelpTimeout)
                                                 and b.outcome == "rerequest"):
            spans.append((offered.pop(b.request_id), e.stamp_ns))
    spans += [(t0, end_ns) for t0 in offered.values()]
    return union_ns(spans) / 1e9


def request_waits(events: Sequence[Envelope]) -> dict[tuple[str, str], list[float]]:
    """(requester, task) -> the waits of its requests, in order of arrival."""
    start: dict[str, tuple[str, str, int]] = {}
    waits: dict[tuple[str, str], list[float]] = {}
    end_ns = max((e.stamp_ns for e in events), default=0)
    done: set[str] = set()
    for e in events:
        b = e.body
        if isinstance(b, HelpRequest) and e.source != COORDINATOR:
            start.setdefault(b.request_id, (b.requester, b.task, e.stamp_ns))
        elif e.source == COORDINATOR and b is not None and \
                isinstance(b, HelpResponse | HelpTimeout) and b.request_id in start \
                and b.request_id not in done:
            if isinstance(b, HelpTimeout) and b.outcome == "rerequest":
                continue
            who, task, t0 = start[b.request_id]
            waits.setdefault((who, task), []).append((e.stamp_ns - t0) / 1e9)
            done.add(b.request_id)
    for rid, (who, task, t0) in start.items():
        if rid not in done:
            waits.setdefault((who, task), []).append((end_ns - t0) / 1e9)
    return waits


def wait_table(events: Sequence[Envelope], requesters: Sequence[str] | None = None
               ) -> dict[str, dict[str, Any]]:
    """`requester:task` -> requests, median and longest wait (s), for summary.json."""
    out: dict[str, dict[str, Any]] = {}
    for (who, task), ws in sorted(request_waits(events).items()):
        if requesters is not None and who not in requesters:
            continue
        out[f"{who}:{task}"] = {"requests": len(ws),
                                "median_wait_s": round(float(np.median(ws)), 3),
                                "max_wait_s": round(float(np.max(ws)), 3)}
    return out
