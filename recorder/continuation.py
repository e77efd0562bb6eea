"""Carrying a recording on after its recorder died: a restarted recorder writes the same
`session.mcap` again, first what its predecessor had flushed (moved aside by the
launcher), then the events the launcher kept that it lacks (the backfill), then what
arrives live. The result is one complete file with no event missing from what the
launcher saw; `jisa replay --verify` reads it like any other.

The backfill file is the launcher's copy of the events the dead recorder had not yet
acknowledged as flushed (`bus_schema.events.RecorderFlushed`): a msgpack array of
`[key, bytes, receive wall time ns]`.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from bus_schema import BusSchemaError, decode_header
from bus_schema.codec import packb, unpackb

from .mcap_store import McapStore, is_quarantine
from .reader import NotMcapError, scan


class ContinuationError(RuntimeError):
    """The previous recording or the backfill cannot be read; one line."""


def write_backfill(path: Path, items: Iterable[tuple[str, bytes, int]]) -> int:
    """Write the backfill whole or not at all (the recorder waits for it to appear)."""
    rows = [[k, bytes(d), int(t)] for k, d, t in items]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(packb(rows))
    tmp.replace(path)
    return len(rows)


def read_backfill(path: Path, wait_s: float = 0.0) -> list[tuple[str, bytes, int]]:
    """The backfill, once it is there (waiting up to `wait_s` for the launcher)."""
    deadline = time.monotonic() + wait_s
    while not path.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    try:
        rows = unpackb(path.read_bytes())
        return [(str(k), bytes(d), int(t)) for k, d, t in rows]
    except OSError as exc:
        raise ContinuationError(f"cannot read the backfill {path}: "
                                f"{exc.strerror or exc}") from None
    except (BusSchemaError, TypeError, ValueError) as exc:
        raise ContinuationError(f"the backfill {path} is malformed: {exc}") from None


@dataclass
class Copied:
    """What the previous file held: per source, the sequence numbers of its events."""

    seqs: dict[str, set[int]]
    events: int
    quarantined: int
    max_stamp_ns: int = 0
    metadata: set[tuple[str, tuple[tuple[str, str], ...]]] = field(default_factory=set)
    held_quarantined: set[tuple[int, bytes]] = field(default_factory=set)


def copy_previous(store: McapStore, previous: Path, into: Copied | None = None) -> Copied:
    """Write every message of `previous` (events and quarantined ones, with their
    receive times) and its metadata into `store`, in file order, but the events and
    metadata `into` says are written already (an earlier file of the same session:
    a recorder restarted twice carries both of its predecessors' files on)."""
    try:
        raw = scan(previous)
    except (OSError, NotMcapError) as exc:
        raise ContinuationError(f"cannot read the previous recording {previous}: {exc}"
                                ) from None
    out = into if into is not None else Copied({}, 0, 0)
    for md in raw.metadata:
        record = (md.name, tuple(sorted(md.metadata.items())))
        if record not in out.metadata:
            out.metadata.add(record)
            store.copy_metadata(md.name, md.metadata)
    for msg in raw.all_messages:
        ch = raw.channels[msg.channel_id]
        if is_quarantine(ch.topic, ch.metadata):
            if (msg.log_time, msg.data) not in out.held_quarantined:
                out.held_quarantined.add((msg.log_time, msg.data))
                store.copy_quarantined(msg.data, msg.log_time, msg.publish_time)
                out.quarantined += 1
            continue
        try:
            header = decode_header(msg.data)
        except BusSchemaError:
            continue  # the reader reports such a message as unreadable; nothing to carry
        held = out.seqs.setdefault(header.source, set())
        if header.seq in held:
            continue
        store.write(ch.topic, header, msg.data, msg.log_time)
        held.add(header.seq)
        out.events += 1
        out.max_stamp_ns = max(out.max_stamp_ns, header.stamp_ns)
    return out


def missing_from(copied: Copied, backfill: Iterable[tuple[str, bytes, int]]
                 ) -> Iterator[tuple[str, bytes, int]]:
    """The backfill's events the previous file lacks (and the ones whose envelope does
    not decode: the recorder quarantines those as it would have)."""
    for key, data, log_ns in backfill:
        try:
            h = decode_header(data)
        except BusSchemaError:
            yield key, data, log_ns
            continue
        if h.seq not in copied.seqs.get(h.source, ()):
            copied.seqs.setdefault(h.source, set()).add(h.seq)
            yield key, data, log_ns
