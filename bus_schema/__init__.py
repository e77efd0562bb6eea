"""bus_schema: the one definition of what travels on the jisa bus.

- `Envelope` and `encode`/`decode` (msgpack, validated on decode),
- one frozen dataclass per event kind (`events`, `interventions`),
- key expressions `jisa/<session>/<source>/<stream>`,
- JSON Schemas for the MCAP schema records (`jsonschema`).
"""

from __future__ import annotations

from . import events, interventions, puzzle, slam
from .codec import DEFAULT_MAX_MESSAGE_BYTES
from .envelope import (
    Envelope,
    EventId,
    Header,
    canonical_bytes,
    check_name,
    decode,
    decode_header,
    encode,
    key_expr,
    session_selector,
)
from .errors import (
    ArrayError,
    BusSchemaError,
    FieldError,
    MalformedMessage,
    MessageTooLarge,
    NonFiniteNumber,
    UnknownKind,
    UnsupportedVersion,
)
from .registry import REGISTRY, Event, Registry, event_kind, upcaster

__all__ = [
    "DEFAULT_MAX_MESSAGE_BYTES",
    "REGISTRY",
    "ArrayError",
    "BusSchemaError",
    "Envelope",
    "Event",
    "EventId",
    "FieldError",
    "Header",
    "MalformedMessage",
    "MessageTooLarge",
    "NonFiniteNumber",
    "Registry",
    "UnknownKind",
    "UnsupportedVersion",
    "canonical_bytes",
    "check_name",
    "decode",
    "decode_header",
    "encode",
    "event_kind",
    "events",
    "interventions",
    "key_expr",
    "puzzle",
    "session_selector",
    "slam",
    "upcaster",
]
