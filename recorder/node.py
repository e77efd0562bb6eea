"""The recorder process: subscribes `jisa/<session>/**`, writes every event to MCAP.

Theory of operation. The Zenoh callback only queues `(key, bytes, receive time)`; one
writer thread decodes and validates each message in full with the bus codec (what is
stored is still the bytes as received), checks per-source sequence numbers, and appends
to the MCAP store. A message whose envelope or body does not decode goes to the
quarantine channel with the reason (readers skip it; `RecorderStats.quarantined` counts
it); one with a valid envelope still counts in its source's sequence numbers. Every
`flush_s` it finishes the current chunk and flushes the file, which bounds what a
`kill -9` can lose. Liveliness tokens tell it when an agent vanishes without
`agent.bye`: that is written as an `agent.lost` event. Its own events (`gap`,
`agent.lost`) have the source id `recorder` and their own sequence numbers. On
SIGTERM it drains what has arrived, then finishes the file (summary and index).

After each flush it tells the launcher how far the file goes (`recorder.flushed`, on
the control key space). A recorder restarted after a crash (`previous`, `backfill`)
writes the same file again: what its predecessor flushed, then what the launcher kept
that the predecessor lost, then the live events, an event it already holds being a
duplicate (`continuation.py`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import zenoh

from agents.runtime.bus import (
    BusConfig,
    liveliness_key,
    open_session,
    recorder_presence_key,
    wait_matched,
)
from agents.runtime.intake import key_source
from agents.runtime.ports import OutputPort
from bus_schema import (
    BusSchemaError,
    Envelope,
    Event,
    Header,
    decode,
    decode_header,
    encode,
    session_selector,
)
from bus_schema.events import AgentBye, AgentLost, Gap, RecorderFlushed

from .continuation import copy_previous, missing_from, read_backfill
from .mcap_store import McapStore

log = logging.getLogger(__name__)

RECORDER_ID = "recorder"
# A liveliness token and the agent's last data travel separately: after a token vanishes
# the recorder waits this long for an `agent.bye` before it writes `agent.lost`.
LOST_GRACE_S = 1.0
WAKE = ("", "wake")
"""An inbox item that only wakes the writer thread (a liveliness item of no agent)."""
BACKFILL_WAIT_S = 30.0
"""A restarted recorder waits this long for the launcher's backfill file..."""
MATCH_WAIT_S = 10.0
"""... and this long for the launcher to hear it, before it says it listens."""
QUARANTINE_WARNINGS = 10


@dataclass
class SourceTrack:
    next_seq: int = 0
    last_seq: int = -1
    said_bye: bool = False
    gone_at: float | None = None
    written: int = 0
    """Every seq below this is in the file: what `recorder.flushed` acknowledges (an event
    that overtook an earlier one of its source does not move it past the earlier)."""
    above: set[int] = field(default_factory=set)
    """Seqs in the file past `written`."""

    def wrote(self, seq: int) -> None:
        if seq < self.written:
            return
        self.above.add(seq)
        while self.written in self.above:
            self.above.discard(self.written)
            self.written += 1

    @classmethod
    def of(cls, seqs: set[int]) -> SourceTrack:
        """The track of a source whose events `seqs` an earlier file holds."""
        track = cls(next_seq=max(seqs) + 1, last_seq=max(seqs))
        for seq in sorted(seqs):
            track.wrote(seq)
        return track


@dataclass
class RecorderStats:
    recorded: int = 0
    invalid: int = 0
    """Messages rejected: envelope or body invalid (each is quarantined)."""
    invalid_body: int = 0
    """Of those, the ones with a valid envelope and an invalid body."""
    quarantined: int = 0
    gaps: int = 0
    missing: int = 0
    reordered: int = 0
    duplicates: int = 0
    """Events received again that the file already holds (after a restart), not written."""
    restarts: int = 0
    """Times this recording was carried on by a restarted recorder."""
    lost_agents: list[str] = field(default_factory=list)
    error: str = ""
    """Why the recorder stopped writing before the end (a full disk, say); empty if not."""

    def to_json(self) -> dict[str, Any]:
        return {"recorded": self.recorded, "invalid": self.invalid,
                "invalid_body": self.invalid_body, "quarantined": self.quarantined,
                "gaps": self.gaps,
                "missing": self.missing, "reordered": self.reordered,
                "duplicates": self.duplicates, "restarts": self.restarts,
                "lost_agents": list(self.lost_agents), "error": self.error}

    @classmethod
    def carried_on(cls, previous: dict[str, Any]) -> RecorderStats:
        """A restarted recorder's start: what its predecessor counted (its events are
        counted again as they are copied)."""
        out = cls()
        for name in ("invalid", "invalid_body", "gaps", "missing", "reordered",
                     "duplicates", "restarts"):
            value = previous.get(name, 0)
            setattr(out, name, value if isinstance(value, int) else 0)
        lost = previous.get("lost_agents", [])
        out.lost_agents = [str(a) for a in lost] if isinstance(lost, list) else []
        out.restarts += 1
        return out


class Recorder:
    def __init__(self, session: str, out: Path, bus: BusConfig,
                 metadata: dict[str, Any] | None = None, flush_s: float = 0.25,
                 stats_path: Path | None = None, previous: tuple[Path, ...] = (),
                 backfill: Path | None = None) -> None:
        self.session = session
        self.out = out
        self.bus = bus
        self.metadata = metadata or {}
        self.flush_s = flush_s
        self.stats_path = stats_path
        self.stats = RecorderStats()
        self.sources: dict[str, SourceTrack] = {}
        self._inbox: queue.SimpleQueue[tuple[str, bytes, int] | tuple[str, str]] = (
            queue.SimpleQueue()
        )
        self._stop = threading.Event()
        self._store: McapStore | None = None
        self._own = OutputPort(None, session, RECORDER_ID)
        self._now_ns = 0
        self.previous = previous
        """A restart: the files the dead recorders wrote (moved aside), oldest first,
        carried on here."""
        self.backfill = backfill
        """A restart: the launcher's copy of what the dead recorder had not flushed."""
        self._held: dict[str, set[int]] = {}
        """After a restart, per source, the seqs already written: a live copy is a
        duplicate."""
        self._ctl: OutputPort | None = None
        self._acked: dict[str, int] = {}

    def request_stop(self, *_: object) -> None:
        self._stop.set()
        # Wake the writer thread out of its wait on the inbox (`SimpleQueue.put` may be
        # called from a signal handler): a wait interrupted by the signal has been seen
        # not to return on Python 3.11, leaving the recorder running after SIGTERM.
        self._inbox.put(WAKE)

    # Zenoh threads: enqueue only.
    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._inbox.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        state = "alive" if sample.kind == zenoh.SampleKind.PUT else "gone"
        self._inbox.put((str(sample.key_expr), state))

    handle_signals = False

    def _install_handlers(self) -> None:
        def handler(signum: int, frame: FrameType | None) -> None:
            self.request_stop()  # no logging here: see agents.runtime.logs

        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)

    def run(self, ready: threading.Event | None = None) -> RecorderStats:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        z = open_session(self.bus)
        if self.handle_signals:  # after Zenoh, which may install handlers of its own
            self._install_handlers()
        self._ctl = OutputPort(z, self.session, RECORDER_ID, prefix="jisa-ctl")
        with open(self.out, "wb") as f:
            self._store = store = McapStore(f)
            if not self.previous:
                store.add_metadata({"session": self.session, **self.metadata})
            store.flush()
            sub = z.declare_subscriber(session_selector(self.session), self._on_sample)
            presence = z.declare_subscriber(recorder_presence_key(self.session), _ignore)
            live = z.liveliness().declare_subscriber(
                session_selector(self.session), self._on_liveliness, history=True
            )
            if self.previous:
                # Subscribed first: what is published from now on waits in the inbox.
                # Saying so (an empty `recorder.flushed`) has the launcher write the
                # backfill: what it kept from before then.
                wait_matched(self._ctl.publisher(RecorderFlushed.STREAM), MATCH_WAIT_S)
                self._ctl.emit(RecorderFlushed({}), 0)
            token = z.liveliness().declare_token(liveliness_key(self.session, RECORDER_ID))
            if ready is not None:
                ready.set()
            log.info("recording session %s to %s", self.session, self.out)
            try:
                if self.previous:
                    self._carry_on(store, self.previous)
                self._loop()
                log.info("stopping: finishing %s", self.out)
            except OSError as exc:
                # A full disk or a vanished volume: stop writing, say so in one line; the
                # chunks already written are kept (`jisa recover` completes the file).
                self.stats.error = f"cannot write {self.out}: {exc.strerror or exc}; " \
                    f"recording stopped after {self.stats.recorded} events"
                log.error("%s", self.stats.error)
            finally:
                token.undeclare()
                presence.undeclare()
                sub.undeclare()
                live.undeclare()
                if not self.stats.error:
                    self._drain(quiet_s=0.0)
                    self._check_lost(float("inf"))
                with contextlib.suppress(OSError):
                    store.finish()
                self._ctl.close()
                z.close()
        with contextlib.suppress(OSError):
            self._write_stats()
        log.info("finished %s: %d events recorded, %d quarantined, %d gap(s), lost agents: "
                 "%s", self.out, self.stats.recorded, self.stats.quarantined, self.stats.gaps,
                 ", ".join(self.stats.lost_agents) or "none")
        return self.stats

    def _loop(self) -> None:
        next_flush = time.monotonic() + self.flush_s
        while not self._stop.is_set():
            try:
                item = self._inbox.get(timeout=0.05)
            except queue.Empty:
                pass
            else:
                self._handle(item)
            self._check_lost(time.monotonic() - LOST_GRACE_S)
            if time.monotonic() >= next_flush:
                assert self._store is not None
                self._store.flush()
                self._write_stats()
                self._ack()
                next_flush = time.monotonic() + self.flush_s
        # Stopping: take in what is still arriving until the bus is quiet, and give an
        # agent whose token has just vanished its grace for the bye.
        self._drain(quiet_s=0.3)
        self._await_byes()

    def _ack(self) -> None:
        """Tell the launcher how far the flushed file goes (when that changed)."""
        upto = {src: t.written for src, t in self.sources.items() if t.written}
        if upto != self._acked and self._ctl is not None:
            self._acked = upto
            self._ctl.emit(RecorderFlushed(upto), self._now_ns)

    def _carry_on(self, store: McapStore, previous: tuple[Path, ...]) -> None:
        """A restart: the predecessor's file, then the launcher's backfill, written
        into this one before anything live."""
        if self.stats_path is not None and self.stats_path.exists():
            with contextlib.suppress(OSError, ValueError):
                before = json.loads(self.stats_path.read_text())
                if isinstance(before, dict):
                    self.stats = RecorderStats.carried_on(before)
        if not self.stats.restarts:
            self.stats.restarts = 1
        copied = None
        for path in previous:
            copied = copy_previous(store, path, copied)
        assert copied is not None
        self.stats.recorded += copied.events
        self.stats.quarantined += copied.quarantined
        for src, seqs in copied.seqs.items():
            if src == RECORDER_ID:
                self._own.next_seq = max(seqs) + 1
            else:
                self.sources[src] = SourceTrack.of(seqs)
        self._now_ns = copied.max_stamp_ns
        if self.backfill is not None:
            for item in missing_from(copied, read_backfill(self.backfill, BACKFILL_WAIT_S)):
                self._handle(item)
        self._held = copied.seqs
        store.flush()
        self._write_stats()
        self._ack()

    def _await_byes(self) -> None:
        """Take in events until every agent whose liveliness token vanished has said
        bye or has been gone for ``LOST_GRACE_S``. The agents stop before the recorder,
        and an agent's bye can arrive after its token's deletion (they travel
        separately): without this the bye still on its way at the stop is an
        ``agent.lost``."""
        while True:
            waiting = [t.gone_at for t in self.sources.values()
                       if t.gone_at is not None and not t.said_bye]
            left = max(waiting, default=0.0) + LOST_GRACE_S - time.monotonic()
            if not waiting or left <= 0:
                return
            try:
                item = self._inbox.get(timeout=min(left, 0.05))
            except queue.Empty:
                continue
            self._handle(item)

    def _drain(self, quiet_s: float) -> None:
        while True:
            try:
                item = self._inbox.get(timeout=quiet_s) if quiet_s else self._inbox.get_nowait()
            except queue.Empty:
                return
            self._handle(item)

    def _handle(self, item: tuple[str, bytes, int] | tuple[str, str]) -> None:
        if len(item) == 2:
            key, state = item
            self._liveliness(key, state)
            return
        key, data, log_ns = item
        assert self._store is not None
        try:
            header = decode_header(data)
        except BusSchemaError as exc:
            # The consuming agents publish the error events; the recorder keeps the bytes.
            self._quarantine(key, data, f"envelope: {_reason(exc)}", log_ns)
            return
        if (owner := key_source(key)) and header.source != owner:
            # Not who it says it is: kept aside, and out of that source's sequence.
            self._quarantine(key, data, f"envelope from {header.source!r} published on "
                             f"{owner!r}'s key", log_ns, header.wall_ns)
            return
        try:
            decode(data)
        except BusSchemaError as exc:
            body_error: BusSchemaError | None = exc
        else:
            body_error = None
        if self._held and header.seq in self._held.get(header.source, ()):
            self.stats.duplicates += 1  # written already, from the predecessor's file
            return
        self._track(header, log_ns)  # before the event: a `gap` precedes what follows it
        if body_error is not None:
            self.stats.invalid_body += 1
            self._quarantine(key, data, f"body of {header.kind} from {header.source} seq "
                             f"{header.seq}: {_reason(body_error)}", log_ns, header.wall_ns)
            return
        self._store.write(key, header, data, log_ns)
        self.stats.recorded += 1

    def _quarantine(self, key: str, data: bytes, reason: str, log_ns: int,
                    wall_ns: int = 0) -> None:
        assert self._store is not None
        self.stats.invalid += 1
        self._store.quarantine(key, data, reason, log_ns, wall_ns)
        # A flood of junk must not fill the log as it fills the quarantine: the first
        # few are warnings, the rest debug records (the stats count them all).
        loud = self.stats.quarantined < QUARANTINE_WARNINGS
        log.log(logging.WARNING if loud else logging.DEBUG, "quarantined a message on %s: "
                "%s%s", key, reason, " (further ones at debug level)"
                if self.stats.quarantined == QUARANTINE_WARNINGS - 1 else "")
        self.stats.quarantined += 1

    def _track(self, header: Header, log_ns: int) -> None:
        """Sequence numbers (a missing range becomes a `gap`), byes and the time."""
        track = self.sources.setdefault(header.source, SourceTrack())
        if header.seq > track.next_seq:
            self._write_own(Gap(header.source, track.next_seq, header.seq - 1), log_ns)
            log.warning("gap: %s seq %d-%d missing", header.source, track.next_seq,
                        header.seq - 1)
            self.stats.gaps += 1
            self.stats.missing += header.seq - track.next_seq
        elif header.seq < track.next_seq:
            self.stats.reordered += 1
        track.next_seq = max(track.next_seq, header.seq + 1)
        track.last_seq = max(track.last_seq, header.seq)
        track.wrote(header.seq)  # the caller writes it next (as an event or quarantined)
        if header.kind == AgentBye.KIND:
            track.said_bye = True
        self._now_ns = max(self._now_ns, header.stamp_ns)

    def _liveliness(self, key: str, state: str) -> None:
        parts = key.split("/")
        if len(parts) != 4 or parts[3] != "alive" or parts[2] == RECORDER_ID:
            return
        agent = parts[2]
        if state == "alive":
            self.sources.setdefault(agent, SourceTrack())
            return
        track = self.sources.get(agent)
        if track is not None:
            track.gone_at = time.monotonic()

    def _check_lost(self, gone_before: float) -> None:
        for agent, track in self.sources.items():
            if track.gone_at is not None and track.gone_at <= gone_before:
                track.gone_at = None
                if not track.said_bye:
                    log.warning("%s lost: its liveliness token went without an agent.bye",
                                agent)
                    self._write_own(AgentLost(agent, track.last_seq), time.time_ns())
                    self.stats.lost_agents.append(agent)

    def _write_own(self, body: Event, log_ns: int) -> Envelope:
        assert self._store is not None
        env = self._own.stamp(body, self._now_ns)
        data = encode(env)
        self._store.write(env.key, decode_header(data), data, log_ns)
        return env

    def _write_stats(self) -> None:
        if self.stats_path is not None:
            tmp = self.stats_path.with_suffix(".tmp")
            tmp.write_text(json.dumps(self.stats.to_json()))
            tmp.replace(self.stats_path)


def _reason(exc: BusSchemaError) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _ignore(sample: zenoh.Sample) -> None:
    pass


def run_recorder(rec: Recorder) -> RecorderStats:
    rec._install_handlers()
    rec.handle_signals = True
    return rec.run()
