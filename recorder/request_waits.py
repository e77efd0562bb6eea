"""How long each request waited for the supervisor: a fold of a recording.

A request waits from its arrival at the coordinator (the requester's `help.request`)
to the coordinator closing it (passing on the answer, or applying the no-response
strategy with a decision). A re-request keeps it waiting; a request still open when the
recording ends waits until its last event. Times are simulated seconds.

A recording holds events in their order of arrival at the recorder, and events of
different sources may arrive out of causal order: the coordinator's small close (or
offer by reference) of a request can be recorded before the requester's own, larger
`help.request`. So every fold here first learns each request from the whole recording
(`request_lives`), then reads its offer and close; none depends on that order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bus_schema import Envelope
from bus_schema.events import COORDINATOR, HelpRequest, HelpResponse, HelpTimeout


@dataclass
class RequestLife:
    """One request as the recording shows it. `close` is the coordinator's answer or
    no-response decision that closed it (a re-request closes nothing), `close_id` that
    event's (source, seq); both None while it is open."""
    requester: str
    task: str
    arrived_ns: int
    offered_ns: int | None = None
    closed_ns: int | None = None
    close: HelpResponse | HelpTimeout | None = None
    close_id: tuple[str, int] | None = None

    def busy_span(self, end_ns: int) -> tuple[int, int] | None:
        """From the first offer to the close (or `end_ns` while open); None if never
        offered."""
        if self.offered_ns is None:
            return None
        return self.offered_ns, self.closed_ns if self.closed_ns is not None else end_ns


def request_lives(events: Sequence[Envelope]) -> dict[str, RequestLife]:
    """request id -> its life, in the order the requests were recorded. A request is
    its first `help.request` from a source other than the coordinator."""
    lives: dict[str, RequestLife] = {}
    for e in events:
        b = e.body
        if isinstance(b, HelpRequest) and e.source != COORDINATOR and \
                b.request_id not in lives:
            lives[b.request_id] = RequestLife(e.source, b.task, e.stamp_ns)
    for e in events:
        b = e.body
        if e.source != COORDINATOR or b is None:
            continue
        life = lives.get(getattr(b, "request_id", ""))
        if life is None:
            continue
        if isinstance(b, HelpRequest):
            if life.offered_ns is None or e.stamp_ns < life.offered_ns:
                life.offered_ns = e.stamp_ns
        elif isinstance(b, HelpResponse | HelpTimeout) and life.close is None and \
                not (isinstance(b, HelpTimeout) and b.outcome == "rerequest"):
            life.closed_ns, life.close, life.close_id = e.stamp_ns, b, e.id
    return lives


def end_of(events: Sequence[Envelope]) -> int:
    """The last stamp of the recording: where open requests stop waiting."""
    return max((e.stamp_ns for e in events), default=0)


def union_ns(spans: Sequence[tuple[int, int]]) -> int:
    """Length of the union of the time spans (overlaps counted once)."""
    total, end = 0, None
    for a, b in sorted(spans):
        if end is None or a > end:
            total, end = total + (b - a), b
        elif b > end:
            total, end = total + (b - end), b
    return total


def busy_ns(lives: Sequence[RequestLife], end_ns: int) -> int:
    """Time during which one of these requests was before the supervisor: from the
    coordinator's first offer to its close (or the end), overlaps counted once."""
    return union_ns([s for life in lives if (s := life.busy_span(end_ns)) is not None])


def supervisor_busy_s(events: Sequence[Envelope], requesters: Sequence[str]) -> float:
    """Simulated seconds during which a request of one of `requesters` was before the
    supervisor (`busy_ns`)."""
    lives = [x for x in request_lives(events).values() if x.requester in requesters]
    return busy_ns(lives, end_of(events)) / 1e9


def request_waits(events: Sequence[Envelope]) -> dict[tuple[str, str], list[float]]:
    """(requester, task) -> the waits of its requests, in order of arrival."""
    end_ns = end_of(events)
    waits: dict[tuple[str, str], list[float]] = {}
    for life in request_lives(events).values():
        stop = life.closed_ns if life.closed_ns is not None else end_ns
        waits.setdefault((life.requester, life.task), []).append(
            (stop - life.arrived_ns) / 1e9)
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
