"""What a recording holds, on one screen (`jisa info`), without decoding its events.

The index-level facts come from the file's summary section (the `mcap` library's
`get_summary`: statistics, chunk indexes, channels, schemas) when the file has one; a
file its writer did not finish has none, and then they come from a pass over its
records (`indexed` is False). Either way the file is also read through
`reader.scan`, which checks every chunk's CRC, so that damage is named; events are not
decoded. The simulated times come from the headers of the first and last messages in
file order (the recorder writes in receive order, so the session's latest stamp is
among its last messages) and of the `session.end` message. The session id, scenario,
seed and the agents' kinds come from the session metadata the recorder wrote, or, when
there is none, from the agents' `agent.hello` messages.
"""

from __future__ import annotations

import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bus_schema import BusSchemaError, decode, decode_header
from bus_schema.events import AgentHello

from .mcap_store import is_quarantine
from .reader import MAGIC, DamageReport, RawRecords, scan, session_metadata

EDGE_MESSAGES = 512
"""How many messages at each end of the file the simulated times are read from."""
_CHUNK_OP = 0x06


@dataclass
class ChannelInfo:
    topic: str
    kind: str
    """The event kind (the channel's metadata), '' if not said."""
    source: str
    """The publishing agent, from the key expression `jisa/<session>/<source>/...`."""
    messages: int
    """As the file's index counts them (or, unindexed, as found)."""
    readable: int
    """Found intact by the integrity pass."""
    encoding: str
    schema: str
    quarantine: bool = False


@dataclass
class AgentInfo:
    id: str
    kind: str
    events: int


@dataclass
class RecordingInfo:
    path: str
    size_bytes: int
    indexed: bool
    """The summary section was read; False: the facts come from a pass over the records."""
    profile: str
    chunks: int
    compression: list[str]
    messages: int
    session: str
    scenario: str | None
    seed: Any
    code_version: str | None
    sim_start_s: float | None
    sim_end_s: float | None
    wall_start_ns: int | None
    wall_end_ns: int | None
    channels: list[ChannelInfo]
    agents: list[AgentInfo]
    quarantined: int
    quarantine_reasons: list[str]
    damage: DamageReport
    notes: list[str] = field(default_factory=list)

    @property
    def sim_duration_s(self) -> float | None:
        if self.sim_start_s is None or self.sim_end_s is None:
            return None
        return self.sim_end_s - self.sim_start_s

    @property
    def wall_duration_s(self) -> float | None:
        if self.wall_start_ns is None or self.wall_end_ns is None:
            return None
        return (self.wall_end_ns - self.wall_start_ns) / 1e9

    @property
    def events(self) -> int:
        """Event messages (the quarantined ones aside)."""
        return sum(c.messages for c in self.channels if not c.quarantine)

    def to_json(self) -> dict[str, Any]:
        return {
            "path": self.path, "size_bytes": self.size_bytes, "indexed": self.indexed,
            "profile": self.profile, "chunks": self.chunks, "compression": self.compression,
            "messages": self.messages, "events": self.events, "session": self.session,
            "scenario": self.scenario, "seed": self.seed, "code_version": self.code_version,
            "sim_start_s": self.sim_start_s, "sim_end_s": self.sim_end_s,
            "sim_duration_s": self.sim_duration_s, "wall_start_ns": self.wall_start_ns,
            "wall_end_ns": self.wall_end_ns, "wall_duration_s": self.wall_duration_s,
            "channels": [{"topic": c.topic, "kind": c.kind, "source": c.source,
                          "messages": c.messages, "readable": c.readable,
                          "encoding": c.encoding, "schema": c.schema,
                          "quarantine": c.quarantine} for c in self.channels],
            "agents": [{"id": a.id, "kind": a.kind, "events": a.events} for a in self.agents],
            "quarantined": self.quarantined, "quarantine_reasons": self.quarantine_reasons,
            "damage": self.damage.to_json(), "notes": self.notes,
        }


@dataclass
class _Index:
    chunks: int
    compression: list[str]
    counts: dict[int, int]
    message_count: int
    start_ns: int | None
    end_ns: int | None


def _summary_index(path: Path) -> _Index | None:
    """The summary section's facts, or None for a file without a readable one."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # cut, damaged: the records are walked instead
        return None
    if summary is None or summary.statistics is None:
        return None
    st = summary.statistics
    return _Index(
        chunks=st.chunk_count or len(summary.chunk_indexes),
        compression=sorted({ci.compression or "none" for ci in summary.chunk_indexes}),
        counts=dict(st.channel_message_counts), message_count=st.message_count,
        start_ns=st.message_start_time if st.message_count else None,
        end_ns=st.message_end_time if st.message_count else None)


def _walk_chunks(data: bytes) -> tuple[int, list[str]]:
    """Chunks and their compressions, from the records' framing alone (no
    decompression); stops at the first record whose framing does not fit."""
    pos, n, kinds = len(MAGIC), 0, set()
    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + length
        if end > len(data):
            break
        if op == _CHUNK_OP and length >= 32:
            (clen,) = struct.unpack_from("<I", data, pos + 9 + 28)
            name = data[pos + 9 + 32:pos + 9 + 32 + clen].decode("utf-8", "replace")
            kinds.add(name or "none")
            n += 1
        pos = end
    return n, sorted(kinds)


def _source_of(topic: str) -> str:
    parts = topic.split("/")
    return parts[2] if len(parts) >= 4 and parts[0] == "jisa" else ""


def _stamps(raw: RawRecords, end_channels: set[int]) -> tuple[float | None, float | None]:
    """The simulated first and last stamps (seconds) from the messages at both ends of
    the file and the session's end."""
    msgs = raw.messages
    edge = msgs if len(msgs) <= 2 * EDGE_MESSAGES else \
        msgs[:EDGE_MESSAGES] + msgs[-EDGE_MESSAGES:]
    edge = edge + [m for m in msgs if m.channel_id in end_channels]
    stamps = []
    for m in edge:
        try:
            stamps.append(decode_header(m.data).stamp_ns)
        except BusSchemaError:  # not an event of ours (another tool's file)
            continue
    if not stamps:
        return None, None
    return min(stamps) / 1e9, max(stamps) / 1e9


def _hello_kinds(raw: RawRecords, hello_channels: set[int]) -> dict[str, str]:
    kinds = {}
    for m in raw.messages:
        if m.channel_id in hello_channels:
            try:
                env = decode(m.data)
            except BusSchemaError:
                continue
            if isinstance(env.body, AgentHello):
                kinds[env.source] = env.body.agent_kind
    return kinds


def recording_info(path: str | Path) -> RecordingInfo:
    """What the recording at `path` holds; raises `reader.NotMcapError` for a file that
    is not MCAP, never for damage (it is in `damage`)."""
    path = Path(path)
    raw = scan(path)
    damage = raw.damage
    data_size = path.stat().st_size
    # A summary that the integrity pass found damaged is not believed.
    summary_ok = damage.complete and not any("summary" in o or "footer" in o
                                             for o in damage.other)
    index = _summary_index(path) if summary_ok else None
    notes = []
    if index is None:
        chunks, compression = _walk_chunks(path.read_bytes())
        notes.append("no index (summary section): the file was read record by record"
                     + (f"; {damage.cut}" if damage.cut else ""))
    else:
        chunks, compression = index.chunks, index.compression
    found = Counter(m.channel_id for m in raw.all_messages)
    channels = []
    for cid, ch in sorted(raw.channels.items(), key=lambda kv: kv[1].topic):
        meta = dict(ch.metadata)
        schema = raw.schemas.get(ch.schema_id)
        counted = index.counts.get(cid, 0) if index is not None else found[cid]
        channels.append(ChannelInfo(
            topic=ch.topic, kind=meta.get("kind", ""), source=_source_of(ch.topic),
            messages=counted, readable=found[cid], encoding=ch.message_encoding,
            schema=schema.name if schema is not None else "",
            quarantine=is_quarantine(ch.topic, meta)))
    meta = session_metadata(raw)
    agents_meta = meta.get("agents")
    listed: list[Any] = agents_meta if isinstance(agents_meta, list) else []
    kinds = {str(a.get("id")): str(a.get("kind")) for a in listed if isinstance(a, dict)}
    hello = {c for c, ch in raw.channels.items() if dict(ch.metadata).get("kind") ==
             "agent.hello"}
    if not kinds:
        kinds = _hello_kinds(raw, hello)
    per_source = Counter[str]()
    for c in channels:
        if c.source:
            per_source[c.source] += c.messages
    agents = [AgentInfo(a, kinds.get(a, "-"), per_source.get(a, 0))
              for a in sorted(set(kinds) | set(per_source))]
    ends = {c for c, ch in raw.channels.items() if dict(ch.metadata).get("kind") ==
            "session.end"}
    sim_start, sim_end = _stamps(raw, ends)
    if index is not None:
        wall_start, wall_end, total = index.start_ns, index.end_ns, index.message_count
    else:
        logs = [m.log_time for m in raw.all_messages]
        wall_start, wall_end = (min(logs), max(logs)) if logs else (None, None)
        total = len(raw.all_messages)
    sessions = sorted({c.topic.split("/")[1] for c in channels if c.source})
    session = str(meta.get("session") or ", ".join(sessions))
    if not raw.all_messages:
        notes.append("the file holds no message" + ("" if damage.complete
                                                     else " before the point it was cut"))
    return RecordingInfo(
        path=str(path), size_bytes=data_size, indexed=index is not None,
        profile=raw.profile, chunks=chunks, compression=compression, messages=total,
        session=session, scenario=meta.get("scenario"), seed=meta.get("seed"),
        code_version=meta.get("code_version"), sim_start_s=sim_start, sim_end_s=sim_end,
        wall_start_ns=wall_start, wall_end_ns=wall_end, channels=channels, agents=agents,
        quarantined=damage.quarantined, quarantine_reasons=damage.quarantine_reasons[:5],
        damage=damage, notes=notes)
