"""What a restart reads and writes: a restarted recorder's copy of its predecessor's file
and of the launcher's backfill, its acknowledgement, and an agent's history."""

from __future__ import annotations

from pathlib import Path

import pytest

from bus_schema import Envelope, decode_header, encode
from bus_schema.events import AgentHello, Clock, LoadSample
from recorder.continuation import (
    ContinuationError,
    copy_previous,
    missing_from,
    read_backfill,
    write_backfill,
)
from recorder.history import history_of, read_history
from recorder.mcap_store import McapStore
from recorder.node import SourceTrack
from recorder.reader import read_recording, scan

S = "s1"


def _env(source: str, seq: int, body: object, stamp: int = 0) -> Envelope:
    return Envelope(S, source, seq, stamp, body)  # type: ignore[arg-type]


def _write(path: Path, envs: list[Envelope], quarantined: int = 0,
           finish: bool = False) -> None:
    with open(path, "wb") as f:
        store = McapStore(f, chunk_size=2048)
        store.add_metadata({"session": S})
        for i, env in enumerate(envs):
            store.write_envelope(env, 1000 + i)
        for i in range(quarantined):
            store.quarantine(f"jisa/{S}/a/load_sample", b"junk", "bad", 5000 + i)
        store.finish() if finish else store.flush()


def test_the_acknowledgement_covers_only_what_is_written_without_a_hole() -> None:
    t = SourceTrack()
    for seq in (0, 1, 3, 4):
        t.wrote(seq)
    assert t.written == 2  # seq 2 overtaken: 3 and 4 are not acknowledged yet
    t.wrote(2)
    assert t.written == 5 and not t.above
    assert SourceTrack.of({0, 1, 2, 5}).written == 3


def test_a_recording_is_carried_on_from_the_old_file_and_the_backfill(tmp_path: Path) -> None:
    old = [_env("a", 0, AgentHello("a", "load", {}, 0, "v"))]
    old += [_env("a", i, LoadSample(i, bytes(40)), i) for i in range(1, 30) if i != 7]
    _write(tmp_path / "old.mcap", old, quarantined=2)  # a recorder killed: unfinished
    backfill = [(e.key, encode(e), 1) for e in
                [_env("a", i, LoadSample(i, bytes(40)), i) for i in range(25, 40)]]
    write_backfill(tmp_path / "bf.msgpack", backfill)
    with open(tmp_path / "new.mcap", "wb") as f:
        store = McapStore(f)
        copied = copy_previous(store, tmp_path / "old.mcap")
        again = copy_previous(store, tmp_path / "old.mcap", copied)  # a second file: no copy
        assert again is copied and copied.events == len(old) and copied.quarantined == 2
        rest = list(missing_from(copied, read_backfill(tmp_path / "bf.msgpack")))
        for key, data, t in rest:
            store.write(key, decode_header(data), data, t)
        store.finish()
    assert [decode_header(d).seq for _, d, _ in rest] == list(range(30, 40))
    rec = read_recording(tmp_path / "new.mcap")
    assert rec.raw.complete and not rec.damage.damaged
    assert sorted(e.seq for e in rec.envelopes) == [s for s in range(40) if s != 7]
    assert len(rec.raw.quarantined) == 2
    assert [m.name for m in rec.raw.metadata] == ["jisa.session"]


def test_a_bad_previous_file_or_backfill_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "x.mcap").write_bytes(b"not mcap")
    with open(tmp_path / "new.mcap", "wb") as f, \
            pytest.raises(ContinuationError, match="cannot read the previous recording"):
        copy_previous(McapStore(f), tmp_path / "x.mcap")
    (tmp_path / "bf").write_bytes(b"\x93\x01")
    with pytest.raises(ContinuationError, match="malformed"):
        read_backfill(tmp_path / "bf")
    with pytest.raises(ContinuationError, match="cannot read the backfill"):
        read_backfill(tmp_path / "none", wait_s=0.05)


def test_an_agents_history_is_its_own_events_and_what_it_subscribes_to(
        tmp_path: Path) -> None:
    from agents.runtime.resume import ResumeError, ResumePoint

    envs = [_env("a", 0, AgentHello("a", "load", {}, 0, "v")),
            _env("launcher", 0, Clock(round=0), 100),
            _env("b", 0, LoadSample(0, b"x"), 50), _env("c", 0, LoadSample(0, b"y"), 50),
            _env("a", 1, LoadSample(1, b"z"), 100)]
    _write(tmp_path / "r.mcap", envs, quarantined=1)
    keys = [f"jisa/{S}/b/load_sample", f"jisa/{S}/a/load_sample", f"jisa/{S}/*/clock"]
    h = history_of(scan(tmp_path / "r.mcap"), "a", keys)
    assert sorted(h.own) == [0, 1]
    assert [(e.source, e.kind) for e in h.inputs] == [("launcher", "clock"),
                                                       ("b", "load.sample")]
    assert h.rejected == {}  # the junk's header does not decode: nobody counted it
    point = ResumePoint(tmp_path / "r.mcap", 2, {"b": 1}, 100, 0)
    assert read_history(point, "a", keys).missing(point) is None
    short = ResumePoint(tmp_path / "r.mcap", 3, {"b": 1}, 100, 0)
    with pytest.raises(ResumeError, match="still lacks 1 of its own 3 events"):
        read_history(short, "a", keys, timeout_s=0.2)
