"""The summary of a load session's recording: what the backbone carried (the traffic
sources' samples) and how the asker's requests fared with the echo supervisor. A pure
fold of the recorded events, independent of their order of arrival at the recorder
(every request is learned before its answers are matched to it)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from bus_schema import Envelope
from bus_schema.events import HelpRequest, HelpResponse, LoadSample


def load_summary(events: Sequence[Envelope]) -> dict[str, Any]:
    samples: Counter[str] = Counter()
    sample_bytes = 0
    for e in events:
        if isinstance(e.body, LoadSample):
            samples[e.source] += 1
            sample_bytes += len(e.body.payload)
    asked = {e.body.request_id for e in events if isinstance(e.body, HelpRequest)}
    answered = {e.body.request_id for e in events
                if isinstance(e.body, HelpResponse) and e.body.request_id in asked}
    return {"samples": dict(sorted(samples.items())), "samples_total": sum(samples.values()),
            "sample_bytes": sample_bytes, "requests": len(asked), "answered": len(answered),
            "unanswered": len(asked - answered)}
