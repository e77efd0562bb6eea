"""Writing events to MCAP: one channel per key expression, one schema per event kind
(JSON Schema generated from the dataclass, message encoding msgpack), the MCAP
`sequence` field filled with the envelope sequence, `log_time` the receive time and
`publish_time` the publisher's wall time.

A message the recorder rejects (its envelope or its body does not decode) is not lost and
does not reach the readers: it goes to the quarantine channel (`QUARANTINE_TOPIC`, kind
`QUARANTINE_KIND`), one msgpack map per message with its key expression, its raw bytes
and the reason, which every reader skips and counts.

Crash safety: chunks are small and `flush()` is called periodically by the recorder, so
a `kill -9` loses at most the events since the last flush; `recover.py` turns such an
unfinished file into a complete, indexed one.
"""

from __future__ import annotations

import json
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from bus_schema import REGISTRY, Envelope, Header, Registry, decode_header, encode
from bus_schema.codec import packb
from bus_schema.jsonschema import envelope_schema_bytes

PROFILE = "jisa"
MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
METADATA_NAME = "jisa.session"
CHUNK_BYTES = 64 * 1024
QUARANTINE_TOPIC = "jisa-recorder/quarantine"
"""Outside the `jisa/<session>/...` key space: no event is ever published there."""
QUARANTINE_KIND = "recorder.quarantine"
QUARANTINE_SCHEMA = json.dumps({
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": QUARANTINE_KIND,
    "description": "A message the recorder rejected, kept as received.",
    "type": "object",
    "required": ["key", "reason", "data"],
    "properties": {"key": {"type": "string"}, "reason": {"type": "string"},
                   "data": {"type": "string", "contentEncoding": "binary"}},
}, sort_keys=True).encode()


def quarantine_record(key: str, data: bytes, reason: str) -> bytes:
    """The message stored on the quarantine channel for one rejected message."""
    return packb({"key": key, "reason": reason, "data": bytes(data)})


def is_quarantine(topic: str, metadata: dict[str, str]) -> bool:
    return topic == QUARANTINE_TOPIC or metadata.get("kind") == QUARANTINE_KIND


class McapStore:
    """An MCAP writer that knows our schemas and channels. Not thread-safe: one writer
    thread owns it."""

    def __init__(self, stream: IO[bytes], registry: Registry = REGISTRY,
                 chunk_size: int = CHUNK_BYTES) -> None:
        self._stream = stream
        # Chunk CRCs are on by default; the data-section CRC also covers the records
        # outside the chunks (metadata, message indexes).
        self._writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                              enable_data_crcs=True)
        self._writer.start(profile=PROFILE, library="jisa recorder")
        self._registry = registry
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.messages = 0
        self.quarantined = 0
        self._quarantine_channel: int | None = None

    def schema_id(self, kind: str) -> int:
        sid = self._schemas.get(kind)
        if sid is None:
            cls = self._registry.kinds[kind]
            sid = self._writer.register_schema(
                name=f"jisa.{kind}", encoding=SCHEMA_ENCODING, data=envelope_schema_bytes(cls)
            )
            self._schemas[kind] = sid
        return sid

    def channel_id(self, topic: str, kind: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._writer.register_channel(
                topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=self.schema_id(kind),
                metadata={"kind": kind},
            )
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, header: Header, data: bytes, log_time_ns: int) -> None:
        self._writer.add_message(
            channel_id=self.channel_id(topic, header.kind),
            log_time=log_time_ns,
            data=data,
            publish_time=header.wall_ns,
            sequence=header.seq & 0xFFFFFFFF,
        )
        self.messages += 1

    def write_envelope(self, env: Envelope, log_time_ns: int) -> None:
        """An event as the recorder would store it had it received it (tests, tools)."""
        data = encode(env)
        self.write(env.key, decode_header(data), data, log_time_ns)

    def quarantine(self, key: str, data: bytes, reason: str, log_time_ns: int,
                   publish_time_ns: int = 0) -> None:
        """Store a rejected message (raw bytes and reason) on the quarantine channel."""
        self.copy_quarantined(quarantine_record(key, data, reason), log_time_ns,
                              publish_time_ns)

    def copy_quarantined(self, record: bytes, log_time_ns: int, publish_time_ns: int = 0
                         ) -> None:
        """Store a quarantine record as it is (one read from an earlier file)."""
        if self._quarantine_channel is None:
            sid = self._writer.register_schema(name=f"jisa.{QUARANTINE_KIND}",
                                               encoding=SCHEMA_ENCODING, data=QUARANTINE_SCHEMA)
            self._quarantine_channel = self._writer.register_channel(
                topic=QUARANTINE_TOPIC, message_encoding=MESSAGE_ENCODING, schema_id=sid,
                metadata={"kind": QUARANTINE_KIND},
            )
        self._writer.add_message(channel_id=self._quarantine_channel, log_time=log_time_ns,
                                 data=record, publish_time=publish_time_ns,
                                 sequence=self.quarantined)
        self.quarantined += 1

    def copy_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record as it is (one read from an earlier file)."""
        self._writer.add_metadata(name, dict(data))

    def add_metadata(self, data: dict[str, Any]) -> None:
        """Metadata values must be strings in MCAP: nested values are JSON-encoded."""
        flat = {k: v if isinstance(v, str) else json.dumps(v, sort_keys=True)
                for k, v in data.items()}
        self._writer.add_metadata(METADATA_NAME, flat)

    def flush(self) -> None:
        self._writer.flush()

    def finish(self) -> None:
        self._writer.finish()
        self._stream.flush()
