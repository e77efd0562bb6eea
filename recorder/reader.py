"""Reading a recording back: decoded envelopes in recorded (file) order, plus the
session metadata. Reads finished and unfinished files alike (a sequential pass with
`NonSeekingReader`); an unfinished file ends where its last complete chunk ends."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from bus_schema import Envelope, decode

from .mcap_store import METADATA_NAME


@dataclass(frozen=True)
class Recorded:
    envelope: Envelope
    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass
class RawRecords:
    """What a sequential pass found; `complete` is False when the file was cut short."""

    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: list[Message]
    metadata: list[Metadata]
    complete: bool
    error: str = ""


MAGIC = b"\x89MCAP0\r\n"


class NotMcapError(ValueError):
    """The file does not start with the MCAP magic: not a recording at all (as opposed
    to a recording cut short, which `scan` reads up to the cut)."""


def scan(path: str | Path) -> RawRecords:
    """Every record a sequential pass can read, stopping cleanly at a truncation.
    Raises `NotMcapError` for a file that is not MCAP."""
    out = RawRecords({}, {}, [], [], complete=False)
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise NotMcapError(f"{path} is not an MCAP file"
                               + (" (it is empty)" if not head else ""))
        f.seek(0)
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    out.schemas[record.id] = record
                elif isinstance(record, Channel):
                    out.channels[record.id] = record
                elif isinstance(record, Message):
                    out.messages.append(record)
                elif isinstance(record, Metadata):
                    out.metadata.append(record)
            out.complete = True
        except Exception as exc:  # mcap raises several types at a torn end
            out.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return out


def session_metadata(raw: RawRecords) -> dict[str, Any]:
    for md in raw.metadata:
        if md.name == METADATA_NAME:
            out: dict[str, Any] = {}
            for k, v in md.metadata.items():
                try:
                    out[k] = json.loads(v)
                except json.JSONDecodeError:
                    out[k] = v
            return out
    return {}


def iter_recorded(path: str | Path) -> Iterator[Recorded]:
    """Decoded events in file order (the order the recorder received them)."""
    raw = scan(path)
    for msg in raw.messages:
        yield Recorded(
            envelope=decode(msg.data),
            topic=raw.channels[msg.channel_id].topic,
            log_time_ns=msg.log_time,
            publish_time_ns=msg.publish_time,
            data=msg.data,
        )


def envelopes(raw: RawRecords) -> list[Envelope]:
    """The decoded events of records already scanned, in file order."""
    return [decode(msg.data) for msg in raw.messages]


def read_envelopes(path: str | Path) -> list[Envelope]:
    return envelopes(scan(path))
