"""One agent's history read back from the recording while the session runs: what a
restarted agent rebuilds from (`agents.runtime.resume`).

The recorder finishes a chunk and flushes the file a few times a second, so an unfinished
recording is readable up to its last flush. `read_history` reads it again until it holds
everything the resume point names, or gives up with one line saying what is missing.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import zenoh

from agents.runtime.intake import key_source
from agents.runtime.resume import History, ResumeError, ResumePoint
from bus_schema import BusSchemaError, decode, decode_header
from bus_schema.codec import unpackb
from bus_schema.events import UNCOUNTED_KINDS

from .reader import NotMcapError, RawRecords, scan


def history_of(raw: RawRecords, agent_id: str, input_keys: Sequence[str],
               clock_source: str = "launcher") -> History:
    """The agent's own events, and the events on its inputs (other sources', decoded
    only for the channels it subscribes to), of records already scanned."""
    keys = [zenoh.KeyExpr(k) for k in input_keys]
    wanted: dict[int, bool] = {}
    own: set[int] = set()
    for cid, ch in raw.channels.items():
        if key_source(ch.topic) == agent_id:
            own.add(cid)
        else:
            k = zenoh.KeyExpr(ch.topic) if ch.topic.startswith("jisa/") else None
            wanted[cid] = k is not None and any(i.intersects(k) for i in keys)
    out = History(agent_id, clock_source)
    for msg in raw.messages:
        if msg.channel_id in own:
            env = decode(msg.data)
            if env.source == agent_id:
                out.own.setdefault(env.seq, env)
        elif wanted.get(msg.channel_id):
            env = decode(msg.data)
            if env.source != agent_id:
                out.inputs.append(env)
    for msg in raw.quarantined:
        try:
            record = unpackb(msg.data)
            key, data = str(record["key"]), bytes(record["data"])
            h = decode_header(data)
        except (BusSchemaError, KeyError, TypeError, ValueError):
            continue
        if h.source != agent_id and h.kind not in UNCOUNTED_KINDS and \
                key.startswith("jisa/") and any(i.intersects(zenoh.KeyExpr(key)) for i in keys):
            out.rejected[h.source] = out.rejected.get(h.source, 0) + 1
    return out


def read_history(point: ResumePoint, agent_id: str, input_keys: Sequence[str],
                 clock_source: str = "launcher", timeout_s: float = 30.0,
                 poll_s: float = 0.1) -> History:
    """Read `point.recording` until it holds everything `point` names."""
    deadline = time.monotonic() + timeout_s
    while True:
        why: str | None
        try:
            history = history_of(scan(point.recording), agent_id, input_keys, clock_source)
        except (OSError, NotMcapError) as exc:
            why = f"a readable recording ({exc})"
        except BusSchemaError as exc:
            raise ResumeError(f"cannot rebuild {agent_id}: {point.recording} holds an event "
                              f"that does not decode: {exc}") from None
        else:
            why = history.missing(point)
            if why is None:
                return history
        if time.monotonic() >= deadline:
            raise ResumeError(f"cannot rebuild {agent_id}: {point.recording} still lacks "
                              f"{why} after {timeout_s:.0f} s")
        time.sleep(poll_s)
