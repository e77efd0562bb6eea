"""What every projector shares: the fold state (`ViewState`) and the registry of
projectors by event kind (`projects` registers one, `chain` adds a second after it)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from bus_schema import Envelope
from bus_schema.events import HelpRequest


@dataclass
class ViewState:
    """What the projection remembers between events (the fold)."""

    pieces: dict[str, np.ndarray[Any, Any]] = field(default_factory=dict)
    requests: dict[str, HelpRequest] = field(default_factory=dict)
    puzzles: list[str] = field(default_factory=list)
    agents: dict[str, str] = field(default_factory=dict)


Projector = Callable[[rr.RecordingStream, ViewState, Envelope], None]
PROJECTORS: dict[type, Projector] = {}


def projects(*kinds: type) -> Callable[[Projector], Projector]:
    def wrap(fn: Projector) -> Projector:
        for k in kinds:
            PROJECTORS[k] = fn
        return fn

    return wrap


def log_text(rec: rr.RecordingStream, text: str, level: str = "INFO") -> None:
    rec.log("log", rr.TextLog(text, level=level))


def chain(kind: type, extra: Projector) -> None:
    """Add `extra` after the projector already registered for `kind`."""
    first = PROJECTORS.get(kind)

    def both(rec: rr.RecordingStream, st: ViewState, e: Envelope) -> None:
        if first is not None:
            first(rec, st, e)
        extra(rec, st, e)

    PROJECTORS[kind] = both


def jpeg(img: np.ndarray[Any, Any]) -> Any:
    """Photographs go in as JPEG: a session logs hundreds of cluster images."""
    return rr.Image(img).compress(jpeg_quality=85)
