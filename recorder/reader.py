"""Reading a recording back: decoded envelopes in recorded (file) order, the session
metadata, and what of the file is damaged.

Theory of operation. `scan` reads the file's records one by one itself (the `mcap`
library parses each record and breaks up each chunk, with its CRC checked), so that one
damaged chunk costs that chunk's messages and nothing else:

- a chunk whose CRC does not match, or that does not decompress or parse, is skipped and
  reported (`DamagedChunk`): its offset, the reason and, from the message indexes that
  follow it (or the summary's chunk index), how many messages on which channels it held;
- a record whose framing is broken (its length points nowhere) is skipped up to the next
  chunk that passes its CRC;
- the file's own checks are verified as well: the data section's CRC (when the writer
  kept one), the summary section's CRC, and the summary's message count;
- a message on the quarantine channel (what the recorder rejected) is skipped and counted,
  never decoded as an event; a message that does not decode is `Unreadable`.

A file that its writer did not finish (no footer: the recorder was killed) is not damage:
it ends where its last complete record ends (`complete` is False). `read_recording`
returns the events plus the `DamageReport`; `iter_recorded` and `read_envelopes` refuse a
damaged file (`DamagedRecording`) unless told otherwise.
"""

from __future__ import annotations

import contextlib
import json
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, cast

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import CRCValidationError, breakup_chunk

from bus_schema import BusSchemaError, Envelope, decode
from bus_schema.codec import unpackb

from .mcap_store import METADATA_NAME, PROFILE, is_quarantine


@dataclass(frozen=True)
class Recorded:
    envelope: Envelope
    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


@dataclass
class DamagedChunk:
    """A chunk that could not be read; its messages are lost."""

    offset: int
    reason: str
    messages: int | None = None
    """How many messages it held (from its message indexes); None: not known."""
    channel_ids: set[int] = field(default_factory=set)
    topics: list[str] = field(default_factory=list)

    def describe(self) -> str:
        n = "an unknown number of messages" if self.messages is None \
            else f"{self.messages} message(s)"
        on = f" on {', '.join(self.topics)}" if self.topics else ""
        return f"chunk at byte {self.offset} ({self.reason}): {n} lost{on}"


@dataclass(frozen=True)
class Unreadable:
    """A message read intact from the file that does not decode as an event."""

    topic: str
    sequence: int
    reason: str


@dataclass
class DamageReport:
    """What of a recording could not be read. Quarantined messages and a truncation are
    not damage: they are counted and noted."""

    chunks: list[DamagedChunk] = field(default_factory=list)
    unreadable: list[Unreadable] = field(default_factory=list)
    other: list[str] = field(default_factory=list)
    """Damage that costs no message the reader knows of (an index, the footer)."""
    unaccounted: int = 0
    """Messages the file's statistics count that were found nowhere."""
    quarantined: int = 0
    quarantine_reasons: list[str] = field(default_factory=list)
    complete: bool = True
    cut: str = ""

    @property
    def damaged(self) -> bool:
        return bool(self.chunks or self.unreadable or self.other or self.unaccounted)

    @property
    def lost(self) -> int:
        """Messages known to be lost (damaged chunks, unaccounted ones)."""
        return sum(c.messages or 0 for c in self.chunks) + self.unaccounted

    def describe(self) -> str:
        """One line naming the damage ('' when there is none)."""
        parts = []
        if self.chunks:
            unknown = any(c.messages is None for c in self.chunks)
            lost = f"{'at least ' if unknown and self.lost else ''}{self.lost} message(s)" \
                if self.lost or not unknown else "an unknown number of messages"
            topics = sorted({t for c in self.chunks for t in c.topics})
            if len(topics) > 6:
                topics = [*topics[:6], f"{len(topics) - 6} more channels"]
            where = ", ".join(f"byte {c.offset} ({c.reason})" for c in self.chunks[:5])
            more = f" and {len(self.chunks) - 5} more" if len(self.chunks) > 5 else ""
            parts.append(f"{len(self.chunks)} damaged chunk(s) at {where}{more}: {lost} lost"
                         + (f" on {', '.join(topics)}" if topics else ""))
        elif self.unaccounted:
            parts.append(f"{self.unaccounted} message(s) lost")
        if self.unreadable:
            first = self.unreadable[0]
            parts.append(f"{len(self.unreadable)} unreadable message(s) (first: {first.topic} "
                         f"seq {first.sequence}: {first.reason})")
        parts.extend(self.other)
        return "; ".join(parts)

    def to_json(self) -> dict[str, Any]:
        return {
            "damaged": self.damaged, "lost": self.lost, "complete": self.complete,
            "cut": self.cut, "quarantined": self.quarantined,
            "damaged_chunks": [{"offset": c.offset, "reason": c.reason,
                                "messages": c.messages, "topics": c.topics}
                               for c in self.chunks],
            "unreadable": [{"topic": u.topic, "sequence": u.sequence, "reason": u.reason}
                           for u in self.unreadable],
            "unaccounted": self.unaccounted, "other": self.other,
        }


@dataclass
class RawRecords:
    """What a pass found; `complete` is False when the file was cut short. `messages`
    holds the events' messages (not the quarantined ones), `all_messages` every message
    read intact, in file order."""

    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: list[Message]
    metadata: list[Metadata]
    complete: bool
    error: str = ""
    quarantined: list[Message] = field(default_factory=list)
    all_messages: list[Message] = field(default_factory=list)
    damage: DamageReport = field(default_factory=DamageReport)
    profile: str = ""


@dataclass
class Recording:
    """The events of a recording that could be read, and what could not."""

    events: list[Recorded]
    damage: DamageReport
    raw: RawRecords

    @property
    def envelopes(self) -> list[Envelope]:
        return [r.envelope for r in self.events]


MAGIC = b"\x89MCAP0\r\n"
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4
_KNOWN_OPS = frozenset(int(op) for op in Opcode)


class NotMcapError(ValueError):
    """The file does not start with the MCAP magic: not a recording at all (as opposed
    to a recording cut short, which `scan` reads up to the cut)."""


class DamagedRecording(BusSchemaError):
    """A recording with damaged or unreadable parts, read by a caller that did not
    accept damage."""

    def __init__(self, path: str | Path, damage: DamageReport) -> None:
        super().__init__(f"{path} is damaged: {damage.describe()}")
        self.damage = damage


def _error_text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _record(op: int, body: bytes) -> McapRecord | None:
    s = ReadDataStream(BytesIO(body))
    readers: dict[int, Any] = {
        Opcode.HEADER: Header.read, Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read,
        Opcode.CHUNK: Chunk.read, Opcode.MESSAGE_INDEX: MessageIndex.read,
        Opcode.METADATA: Metadata.read, Opcode.DATA_END: DataEnd.read,
        Opcode.CHUNK_INDEX: ChunkIndex.read, Opcode.STATISTICS: Statistics.read,
        Opcode.FOOTER: Footer.read,
    }
    if op == Opcode.MESSAGE:
        return cast(McapRecord, Message.read(s, len(body)))
    read = readers.get(op)
    return None if read is None else cast(McapRecord, read(s))


def _frame(data: bytes, pos: int, limit: int) -> tuple[int, int] | None:
    """(opcode, end) of the record at `pos`, if its framing fits within `limit`."""
    if limit - pos < 9:
        return None
    op = data[pos]
    (length,) = struct.unpack_from("<Q", data, pos + 1)
    end = pos + 9 + length
    if op not in _KNOWN_OPS or end > limit:
        return None
    return op, end


def _open_chunk(chunk: Chunk) -> list[McapRecord]:
    """The records of a chunk, its CRC checked; raises on any damage."""
    if chunk.compression not in ("zstd", "lz4", ""):
        raise ValueError(f"unknown compression {chunk.compression!r}")
    return breakup_chunk(chunk, validate_crc=True)


def _next_chunk(data: bytes, pos: int, limit: int) -> int | None:
    """The offset of the next chunk after `pos` that parses and passes its CRC."""
    q = data.find(bytes([Opcode.CHUNK]), pos + 1, limit)
    while q != -1:
        framed = _frame(data, q, limit)
        if framed is not None and framed[0] == Opcode.CHUNK:
            try:
                chunk = _record(Opcode.CHUNK, data[q + 9:framed[1]])
                assert isinstance(chunk, Chunk)
                if chunk.uncompressed_crc:
                    _open_chunk(chunk)
                    return q
            except Exception:  # not a chunk after all: keep looking
                pass
        q = data.find(bytes([Opcode.CHUNK]), q + 1, limit)
    return None


@dataclass
class _Summary:
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    statistics: Statistics | None = None


def _read_summary(data: bytes, start: int, end: int, lenient: bool = False) -> _Summary:
    """The summary's records; `lenient`: what parses before the first broken record."""
    out = _Summary()
    pos = start
    while pos < end:
        framed = _frame(data, pos, end)
        if framed is None:
            if lenient:
                break
            raise ValueError(f"broken record at byte {pos}")
        try:
            rec = _record(framed[0], data[pos + 9:framed[1]])
        except Exception:
            if lenient:
                break
            raise
        if isinstance(rec, Channel):
            out.channels[rec.id] = rec
        elif isinstance(rec, Schema):
            out.schemas[rec.id] = rec
        elif isinstance(rec, ChunkIndex):
            out.chunk_indexes.append(rec)
        elif isinstance(rec, Statistics):
            out.statistics = rec
        pos = framed[1]
    return out


def _indexed_count(data: bytes, ci: ChunkIndex) -> tuple[int, set[int]] | None:
    """How many messages a chunk held, on which channels, from its message indexes."""
    n, ids = 0, set()
    for cid, off in ci.message_index_offsets.items():
        framed = _frame(data, off, len(data))
        if framed is None or framed[0] != Opcode.MESSAGE_INDEX:
            return None
        try:
            mi = _record(Opcode.MESSAGE_INDEX, data[off + 9:framed[1]])
        except Exception:  # a damaged index: the count is unknown
            return None
        assert isinstance(mi, MessageIndex)
        n += len(mi.records)
        ids.add(cid)
    return n, ids


def scan(path: str | Path) -> RawRecords:
    """Every record that can be read, skipping damaged chunks and stopping cleanly at a
    truncation; `damage` says what was skipped. Raises `NotMcapError` for a file that is
    not MCAP."""
    data = Path(path).read_bytes()
    if data[:len(MAGIC)] != MAGIC:
        raise NotMcapError(f"{path} is not an MCAP file" + (" (it is empty)" if not data else ""))
    out = RawRecords({}, {}, [], [], complete=True)
    damage = out.damage
    summary: _Summary | None = None
    data_end = len(data)
    fpos = len(data) - len(MAGIC) - _FOOTER_BYTES
    footer_framed = fpos >= len(MAGIC) and data[fpos] == Opcode.FOOTER and \
        struct.unpack_from("<Q", data, fpos + 1)[0] == _FOOTER_BYTES - 9
    tail_magic = len(data) >= 2 * len(MAGIC) and data[-len(MAGIC):] == MAGIC
    finished = footer_framed or tail_magic
    if finished:
        data_end = max(fpos, len(MAGIC))
        if not tail_magic:
            damage.other.append("the file's end mark is damaged")
        if not footer_framed:
            damage.other.append("the footer is damaged")
        else:
            footer = Footer.read(ReadDataStream(BytesIO(data[fpos + 9:fpos + _FOOTER_BYTES])))
            start = footer.summary_start
            if start and not len(MAGIC) <= start <= fpos:
                damage.other.append("the footer is damaged (its summary offset points outside "
                                    "the file)")
            else:
                crc = zlib.crc32(data[start:fpos + _FOOTER_BYTES - 4] if start
                                 else data[fpos:fpos + _FOOTER_BYTES - 4])
                if footer.summary_crc and crc != footer.summary_crc:
                    damage.other.append("the summary section (the file's index) is damaged")
                    # Its channel definitions may still name the channels of messages
                    # whose own definitions were in a damaged chunk; nothing else is used.
                    summary = _Summary()
                    with contextlib.suppress(Exception):
                        kept = _read_summary(data, start, fpos, lenient=True)
                        summary.channels, summary.schemas = kept.channels, kept.schemas
                else:
                    try:
                        summary = _read_summary(data, start, fpos) if start else _Summary()
                    except Exception as exc:
                        damage.other.append(f"the summary section is unreadable ({exc})")
                    if start and summary is not None:
                        data_end = start
    chunk_offsets: set[int] = set()
    pending: DamagedChunk | None = None  # a damaged chunk whose message indexes follow
    pos = len(MAGIC)
    while pos < data_end:
        framed = _frame(data, pos, data_end)
        rec: McapRecord | None = None
        if framed is not None:
            try:
                rec = _record(framed[0], data[pos + 9:framed[1]])
            except Exception:  # a damaged record: resynchronise below
                framed = None
        if framed is None:
            nxt = _next_chunk(data, pos, data_end)
            if nxt is None and not finished:
                out.complete = damage.complete = False
                out.error = damage.cut = (f"cut at byte {len(data)}, inside the record at "
                                          f"byte {pos}")
                break
            what = "a chunk record" if data[pos] == Opcode.CHUNK else "records"
            resume = data_end if nxt is None else nxt
            if data[pos] == Opcode.CHUNK:
                damage.chunks.append(DamagedChunk(pos, "its header is damaged"))
                chunk_offsets.add(pos)
            else:
                damage.other.append(f"{what} at bytes {pos}-{resume} cannot be parsed")
            pending = None
            pos = resume
            continue
        pos_end = framed[1]
        if isinstance(rec, MessageIndex):
            if pending is not None:
                pending.messages = (pending.messages or 0) + len(rec.records)
                pending.channel_ids.add(rec.channel_id)
        else:
            pending = None
        if isinstance(rec, Header):
            out.profile = rec.profile
        elif isinstance(rec, Schema):
            out.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            out.channels[rec.id] = rec
        elif isinstance(rec, Message):
            out.all_messages.append(rec)
        elif isinstance(rec, Metadata):
            out.metadata.append(rec)
        elif isinstance(rec, Chunk):
            chunk_offsets.add(pos)
            try:
                inner = _open_chunk(rec)
            except CRCValidationError:
                pending = DamagedChunk(pos, "CRC mismatch")
                damage.chunks.append(pending)
            except Exception as exc:  # zstd, lz4, a torn inner record
                pending = DamagedChunk(pos, f"unreadable: {_error_text(exc)}")
                damage.chunks.append(pending)
            else:
                for r in inner:
                    if isinstance(r, Schema):
                        out.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        out.channels[r.id] = r
                    elif isinstance(r, Message):
                        out.all_messages.append(r)
        elif isinstance(rec, DataEnd):
            if rec.data_section_crc and not damage.chunks and \
                    zlib.crc32(data[:pos]) != rec.data_section_crc:
                damage.other.append("the data section's CRC does not match (a record outside "
                                    "the chunks, e.g. the metadata or an index, is damaged)")
            break
        elif isinstance(rec, Footer):
            break
        pos = pos_end
    if not finished and out.complete:  # it ends on a record boundary, unfinished all the same
        out.complete = damage.complete = False
        out.error = damage.cut = f"no summary after byte {pos} (its writer did not finish it)"
    _account(data, out, summary, chunk_offsets)
    return out


def _account(data: bytes, out: RawRecords, summary: _Summary | None,
             chunk_offsets: set[int]) -> None:
    """Channels from the summary, the lost messages counted, the messages sorted into
    events, quarantined and unreadable."""
    damage = out.damage
    if summary is not None:
        for cid, ch in summary.channels.items():
            out.channels.setdefault(cid, ch)
        for sid, sc in summary.schemas.items():
            out.schemas.setdefault(sid, sc)
        by_offset = {ci.chunk_start_offset: ci for ci in summary.chunk_indexes}
        for dc in damage.chunks:
            ci = by_offset.get(dc.offset)
            if dc.messages is None and ci is not None:
                counted = _indexed_count(data, ci)
                if counted is not None:
                    dc.messages, dc.channel_ids = counted
        for off, ci in sorted(by_offset.items()):
            if off in chunk_offsets:
                continue  # read, or already reported
            counted = _indexed_count(data, ci)
            dc = DamagedChunk(off, "not reachable: the records before it are damaged")
            if counted is not None:
                dc.messages, dc.channel_ids = counted
            damage.chunks.append(dc)
        damage.chunks.sort(key=lambda c: c.offset)
    for dc in damage.chunks:
        dc.topics = sorted(out.channels[c].topic for c in dc.channel_ids if c in out.channels)
    for m in out.all_messages:
        channel = out.channels.get(m.channel_id)
        if channel is None:
            damage.unreadable.append(Unreadable(
                f"channel {m.channel_id}", m.sequence,
                "its channel's definition is in a damaged part of the file"))
        elif is_quarantine(channel.topic, dict(channel.metadata)):
            out.quarantined.append(m)
            damage.quarantine_reasons.append(_quarantine_reason(m.data))
        else:
            out.messages.append(m)
    damage.quarantined = len(out.quarantined)
    if summary is not None and summary.statistics is not None:
        known = len(out.all_messages) + damage.lost
        missing = summary.statistics.message_count - known
        unknown = [c for c in damage.chunks if c.messages is None]
        if missing > 0 and len(unknown) == 1:
            unknown[0].messages = missing
        elif missing > 0:
            damage.unaccounted = missing


def _quarantine_reason(data: bytes) -> str:
    try:
        rec = unpackb(data)
        return f"{rec['key']}: {rec['reason']}"
    except Exception as exc:  # a quarantine record of another version
        return f"(quarantine record unreadable: {_error_text(exc)})"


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


def recording_of(raw: RawRecords) -> Recording:
    """Decode the events of records already scanned. In a jisa recording a message that
    does not decode is reported as unreadable; in a file another tool wrote (another
    MCAP profile) it raises `BusSchemaError`: not a recording of ours."""
    events = []
    for msg in raw.messages:
        topic = raw.channels[msg.channel_id].topic
        try:
            env = decode(msg.data)
        except BusSchemaError as exc:
            if raw.profile != PROFILE:
                raise
            raw.damage.unreadable.append(Unreadable(topic, msg.sequence, _error_text(exc)))
            continue
        events.append(Recorded(env, topic, msg.log_time, msg.publish_time, msg.data))
    return Recording(events, raw.damage, raw)


def read_recording(path: str | Path) -> Recording:
    """The events that can be read, with the report of what cannot; never raises for
    damage (`NotMcapError`, or `BusSchemaError` for another tool's MCAP file)."""
    return recording_of(scan(path))


def read_undamaged(path: str | Path, allow_damaged: bool = False) -> Recording:
    """`read_recording`, raising `DamagedRecording` for a damaged file unless
    `allow_damaged` (then what is readable)."""
    rec = read_recording(path)
    if rec.damage.damaged and not allow_damaged:
        raise DamagedRecording(path, rec.damage)
    return rec


def iter_recorded(path: str | Path, allow_damaged: bool = False) -> Iterator[Recorded]:
    """Decoded events in file order (the order the recorder received them), quarantined
    messages skipped. Raises `DamagedRecording` on a damaged file unless
    `allow_damaged`."""
    yield from read_undamaged(path, allow_damaged).events


def envelopes(raw: RawRecords) -> list[Envelope]:
    """The decoded events of records already scanned, in file order (quarantined ones
    skipped); raises `BusSchemaError` for one that does not decode."""
    return [decode(msg.data) for msg in raw.messages]


def read_envelopes(path: str | Path, allow_damaged: bool = False) -> list[Envelope]:
    return [r.envelope for r in iter_recorded(path, allow_damaged)]


def recording_problems(raw: RawRecords | None, recorder_stats: dict[str, Any]) -> list[str]:
    """What makes a session's recording not ok, one phrase each: messages the recorder
    quarantined (invalid), events lost on the way (gaps in the sequence numbers), and
    damaged or unreadable parts of the file. A file cut short is not one of them."""
    out = []
    quarantined = max(len(raw.quarantined) if raw is not None else 0,
                      int(recorder_stats.get("quarantined", 0)))
    if quarantined:
        out.append(f"{quarantined} invalid event(s) quarantined")
    missing = int(recorder_stats.get("missing", 0))
    if missing:
        out.append(f"{missing} event(s) lost (gaps in the sequence numbers)")
    if raw is not None and raw.damage.damaged:
        out.append(f"the recording is damaged: {raw.damage.describe()}")
    return out
