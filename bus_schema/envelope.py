"""The envelope every event travels in, and the encode/decode entry points.

Wire form: a msgpack map
`{schema, kind, version, session, source, seq, stamp_ns, wall_ns, causes, body}`.
`stamp_ns` is logical (simulation or log) time and the only time logic may use;
`wall_ns` is the publisher's wall clock, recorded for diagnostics only. `causes` lists
the `(source, seq)` of the inputs the source consumed since its previous output, in
consumption order: replay feeds them back in exactly that order.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from .codec import DEFAULT_MAX_MESSAGE_BYTES, dataclass_converter, packb, unpackb
from .errors import FieldError, MalformedMessage
from .registry import REGISTRY, Event, Registry

ENVELOPE_SCHEMA = 1
ENVELOPE_FIELDS = frozenset(
    ("schema", "kind", "version", "session", "source", "seq", "stamp_ns", "wall_ns", "causes",
     "body")
)
_NAME = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")
_U63 = (1 << 63) - 1

EventId = tuple[str, int]


@dataclass(frozen=True, slots=True)
class Envelope:
    session: str
    source: str
    seq: int
    stamp_ns: int
    body: Event
    causes: tuple[EventId, ...] = ()
    wall_ns: int = 0
    schema: int = ENVELOPE_SCHEMA

    @property
    def kind(self) -> str:
        return self.body.KIND

    @property
    def id(self) -> EventId:
        return (self.source, self.seq)

    @property
    def key(self) -> str:
        return key_expr(self.session, self.source, self.body.STREAM)


@dataclass(frozen=True, slots=True)
class Header:
    """The envelope without its body, for consumers that route or record only."""

    session: str
    source: str
    seq: int
    stamp_ns: int
    wall_ns: int
    kind: str
    version: int
    causes: tuple[EventId, ...]


def key_expr(session: str, source: str, stream: str) -> str:
    return f"jisa/{session}/{source}/{stream}"


def session_selector(session: str) -> str:
    return f"jisa/{session}/**"


def check_name(what: str, value: str) -> str:
    """Session and agent ids become key-expression segments: keep them plain."""
    if not isinstance(value, str) or not _NAME.match(value):
        raise ValueError(f"{what} must be 1-64 characters of letters, digits, '_' or '-'")
    return value


def body_to_wire(body: Event) -> dict[str, Any]:
    to, _ = dataclass_converter(type(body))
    return to(body)  # type: ignore[no-any-return]


def encode(env: Envelope) -> bytes:
    return packb(
        {
            "schema": env.schema,
            "kind": env.body.KIND,
            "version": env.body.VERSION,
            "session": env.session,
            "source": env.source,
            "seq": env.seq,
            "stamp_ns": env.stamp_ns,
            "wall_ns": env.wall_ns,
            "causes": [list(c) for c in env.causes],
            "body": body_to_wire(env.body),
        }
    )


def canonical_bytes(body: Event) -> bytes:
    """The byte form replay compares: msgpack of `[kind, body]`, declaration order."""
    return packb([body.KIND, body_to_wire(body)])


def _header_from(raw: Any, registry: Registry) -> tuple[Header, type[Event]]:
    if type(raw) is not dict:
        raise MalformedMessage("an envelope must be a msgpack map")
    keys = raw.keys()
    if keys != ENVELOPE_FIELDS:
        missing = sorted(ENVELOPE_FIELDS - keys)
        extra = sorted(str(k) for k in keys - ENVELOPE_FIELDS)
        raise FieldError("envelope", f"missing fields {missing}, unexpected fields {extra}")
    if raw["schema"] != ENVELOPE_SCHEMA or type(raw["schema"]) is not int:
        raise FieldError("envelope.schema", f"unsupported envelope schema {raw['schema']!r}")
    cls = registry.lookup(raw["kind"], raw["version"])
    for name in ("session", "source"):
        v = raw[name]
        if type(v) is not str or not _NAME.match(v):
            raise FieldError(f"envelope.{name}", f"not a valid id: {v!r}")
    for name in ("seq", "stamp_ns", "wall_ns"):
        v = raw[name]
        if type(v) is not int or not 0 <= v <= _U63:
            raise FieldError(f"envelope.{name}", f"must be an integer in 0..2^63-1, got {v!r}")
    causes_raw = raw["causes"]
    if type(causes_raw) is not list:
        raise FieldError("envelope.causes", "must be a list of [source, seq] pairs")
    causes = []
    for i, c in enumerate(causes_raw):
        if (
            type(c) is not list
            or len(c) != 2
            or type(c[0]) is not str
            or not _NAME.match(c[0])
            or type(c[1]) is not int
            or not 0 <= c[1] <= _U63
        ):
            raise FieldError(f"envelope.causes[{i}]", f"not a [source, seq] pair: {c!r}")
        causes.append((c[0], c[1]))
    header = Header(
        session=raw["session"],
        source=raw["source"],
        seq=raw["seq"],
        stamp_ns=raw["stamp_ns"],
        wall_ns=raw["wall_ns"],
        kind=raw["kind"],
        version=raw["version"],
        causes=tuple(causes),
    )
    return header, cls


def decode_header(
    data: bytes, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES, registry: Registry = REGISTRY
) -> Header:
    """Validate the envelope and the kind/version, not the body (the recorder's path)."""
    header, _ = _header_from(unpackb(data, max_bytes), registry)
    return header


def decode(
    data: bytes, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES, registry: Registry = REGISTRY
) -> Envelope:
    """Decode and validate a whole message. Raises only `BusSchemaError`."""
    raw = unpackb(data, max_bytes)
    header, cls = _header_from(raw, registry)
    body_raw = raw["body"]
    if type(body_raw) is not dict:
        raise FieldError("body", "must be a map")
    if header.version < cls.VERSION:
        body_raw = registry.upcast(header.kind, header.version, body_raw)
    _, frm = dataclass_converter(cls)
    try:
        body = frm(body_raw, "body")
    except (TypeError, ValueError) as exc:  # a __post_init__ check of the dataclass
        raise FieldError("body", str(exc)) from None
    return Envelope(
        session=header.session,
        source=header.source,
        seq=header.seq,
        stamp_ns=header.stamp_ns,
        body=body,
        causes=header.causes,
        wall_ns=header.wall_ns,
    )
