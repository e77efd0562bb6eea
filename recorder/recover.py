"""`jisa recover`: rewrite an unfinished or damaged MCAP (its writer died before
`finish()`, or some of its bytes changed) as a complete, indexed file with everything
that could be read: every chunk that passes its CRC, wherever it is in the file (a
damaged chunk costs its own messages, not the rest), and the quarantine channel as it
was."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mcap.writer import CompressionType, Writer

from .mcap_store import CHUNK_BYTES, PROFILE
from .reader import DamageReport, scan


@dataclass(frozen=True)
class RecoveryReport:
    messages: int
    channels: int
    schemas: int
    was_complete: bool
    stopped_at: str
    damage: DamageReport = field(default_factory=DamageReport)
    """What of the input could not be saved (damaged chunks, lost messages)."""


def recover(src: str | Path, dst: str | Path) -> RecoveryReport:
    if Path(src).resolve() == Path(dst).resolve():
        raise ValueError("recover writes a new file: the output must differ from the input")
    raw = scan(src)
    with open(dst, "wb") as f:
        w = Writer(f, chunk_size=CHUNK_BYTES * 16, compression=CompressionType.ZSTD,
                   enable_data_crcs=True)
        w.start(profile=raw.profile or PROFILE, library="jisa recover")
        schema_ids: dict[int, int] = {}
        for sid, s in raw.schemas.items():
            schema_ids[sid] = w.register_schema(name=s.name, encoding=s.encoding, data=s.data)
        channel_ids: dict[int, int] = {}
        for cid, c in raw.channels.items():
            channel_ids[cid] = w.register_channel(
                topic=c.topic, message_encoding=c.message_encoding,
                schema_id=schema_ids.get(c.schema_id, 0), metadata=dict(c.metadata),
            )
        for md in raw.metadata:
            w.add_metadata(md.name, dict(md.metadata))
        kept = 0
        for m in raw.all_messages:  # events and quarantined ones, in file order
            if m.channel_id in channel_ids:
                w.add_message(channel_id=channel_ids[m.channel_id], log_time=m.log_time,
                              data=m.data, publish_time=m.publish_time, sequence=m.sequence)
                kept += 1
        w.finish()
    return RecoveryReport(kept, len(channel_ids), len(schema_ids), raw.complete, raw.error,
                          raw.damage)
