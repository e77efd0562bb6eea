"""One bad message or a few changed bytes must not ruin a recording, nor pass unnoticed:
the recorder quarantines what does not decode (envelope or body) and every reader skips
it; readers check chunk CRCs, read every undamaged chunk and name what is damaged; the
commands refuse a damaged file (exit 1) unless `--allow-damaged`; `recover` salvages
every undamaged chunk; a file cut short is still read with its note."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from agents.runtime.bus import BusConfig
from bus_schema import Envelope, encode
from bus_schema.codec import packb, unpackb
from bus_schema.events import AgentHello, LoadSample
from coordinator.cli.app import app
from recorder.mcap_store import QUARANTINE_TOPIC, McapStore
from recorder.node import Recorder
from recorder.reader import (
    DamagedRecording,
    iter_recorded,
    read_recording,
    recording_problems,
    scan,
)
from recorder.recover import recover

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
runner = CliRunner()


def _run(*args: str) -> tuple[int, str, str]:
    res = runner.invoke(app, list(args), env={"COLUMNS": "400"})
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res.exit_code, res.stdout, res.stderr


def _bad_body(env: Envelope) -> bytes:
    """`env` on the wire with a valid envelope and a body that does not decode."""
    raw = unpackb(encode(env))
    raw["body"]["index"] = "not a number"
    return packb(raw)


def _recorded_with_a_bad_body(tmp_path: Path) -> tuple[Path, Recorder]:
    """What the recorder's writer makes of a hello, a sample with a malformed body, two
    good samples and a message that is not an envelope at all."""
    out = tmp_path / "s.mcap"
    rec = Recorder("s1", out, BusConfig())
    hello = Envelope("s1", "a", 0, 0, AgentHello("a", "load", {}, 0, "v"))
    samples = [Envelope("s1", "a", i, i, LoadSample(i, bytes(8))) for i in (1, 2, 3)]
    with open(out, "wb") as f:
        rec._store = store = McapStore(f)
        rec._handle((hello.key, encode(hello), time.time_ns()))
        rec._handle((samples[0].key, _bad_body(samples[0]), time.time_ns()))
        for env in samples[1:]:
            rec._handle((env.key, encode(env), time.time_ns()))
        rec._handle(("jisa/s1/x/load_sample", b"\xc1not msgpack", time.time_ns()))
        store.finish()
    return out, rec


def test_a_bad_body_is_quarantined_and_the_rest_reads(tmp_path: Path) -> None:
    out, rec = _recorded_with_a_bad_body(tmp_path)
    assert rec.stats.quarantined == 2 and rec.stats.invalid_body == 1
    assert rec.stats.to_json()["quarantined"] == 2
    assert rec.stats.gaps == 0  # the bad body still counts in its source's sequence
    recording = read_recording(out)
    assert [(e.kind, e.seq) for e in recording.envelopes] == [
        ("agent.hello", 0), ("load.sample", 2), ("load.sample", 3)]
    d = recording.damage
    assert not d.damaged and d.quarantined == 2
    assert "body of load.sample from a seq 1" in d.quarantine_reasons[0]
    assert d.quarantine_reasons[1].startswith("jisa/s1/x/load_sample: envelope:")
    assert len(list(iter_recorded(out))) == 3
    # the quarantine channel keeps the raw bytes and the reason, readable by mcap itself
    with open(out, "rb") as f:
        kept = [unpackb(m.data) for _, ch, m in make_reader(f).iter_messages()
                if ch.topic == QUARANTINE_TOPIC]
    assert kept[0]["data"] == _bad_body(Envelope("s1", "a", 1, 1, LoadSample(1, bytes(8))))
    assert "FieldError" in kept[0]["reason"]
    assert recording_problems(scan(out), rec.stats.to_json()) == [
        "2 invalid event(s) quarantined"]
    # every reader reads the rest and says what it skipped
    code, stdout, err = _run("inspect", str(out))
    assert code == 0, err
    assert "2 quarantined message(s) skipped" in err and "quarantined: 2" in stdout
    code, stdout, err = _run("view", str(out), "-o", str(tmp_path / "s.rrd"))
    assert code == 0 and "3 events projected" in stdout, err


def _chunk_offsets(path: Path) -> list[tuple[int, int]]:
    """(start, length) of every chunk, from the file's own index."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sorted((ci.chunk_start_offset, ci.chunk_length) for ci in summary.chunk_indexes)


def _flip(src: Path, dst: Path, chunk: int, n: int = 5) -> int:
    """A copy of `src` with `n` bytes flipped in the middle of chunk number `chunk`;
    returns the chunk's offset."""
    start, length = _chunk_offsets(src)[chunk]
    data = bytearray(src.read_bytes())
    for k in range(n):
        data[start + length // 2 + 7 * k] ^= 0x5A
    dst.write_bytes(bytes(data))
    return start


@pytest.mark.parametrize("name", ["load-session.mcap", "puzzle-session.mcap"])
def test_flipped_bytes_are_found_and_named(name: str, tmp_path: Path) -> None:
    bad = tmp_path / name
    offset = _flip(GOLDEN / name, bad, chunk=2)
    whole = read_recording(GOLDEN / name)
    got = read_recording(bad)
    d = got.damage
    assert d.damaged and d.complete
    [chunk] = d.chunks
    assert chunk.offset == offset and chunk.messages and chunk.topics
    # exactly that chunk's messages are gone; every other chunk is read
    assert len(got.events) == len(whole.events) - chunk.messages
    assert {r.data for r in got.events} <= {r.data for r in whole.events}
    with pytest.raises(DamagedRecording, match=f"chunk.* at byte {offset}"):
        list(iter_recorded(bad))
    for args in (["inspect", str(bad)], ["replay", str(bad), "--verify"],
                 ["view", str(bad), "-o", str(tmp_path / "out.rrd")]):
        code, stdout, err = _run(*args)
        assert code == 1, (args, stdout, err)
        [line] = [ln for ln in err.splitlines() if ln.startswith("error:")]
        assert f"is damaged: 1 damaged chunk(s) at byte {offset}" in line
        assert f"{chunk.messages} message(s) lost" in line
        assert "no divergence" not in stdout
        assert not (tmp_path / "out.rrd").exists()
    code, stdout, err = _run("inspect", str(bad), "--allow-damaged")
    assert code == 0 and "is damaged" in err and "damaged:" in stdout, err
    code, stdout, err = _run("view", str(bad), "-o", str(tmp_path / "out.rrd"),
                             "--allow-damaged")
    assert code == 0 and f"{len(got.events)} events projected" in stdout, err
    code, stdout, err = _run("replay", str(bad), "--verify", "--allow-damaged")
    # the agents that lost events (or consumed lost ones) cannot be checked: skipped
    assert "is damaged" in err and "damaged part of the recording" in stdout, stdout + err
    assert code == 0 and "no divergence in what is readable" in stdout, stdout + err


def test_recover_salvages_every_undamaged_chunk(tmp_path: Path) -> None:
    src = GOLDEN / "puzzle-session.mcap"
    bad = tmp_path / "bad.mcap"
    _flip(src, bad, chunk=1)
    whole = read_recording(src)
    damage = read_recording(bad).damage
    [chunk] = damage.chunks
    assert chunk.messages
    fixed = tmp_path / "fixed.mcap"
    report = recover(bad, fixed)
    # not just the prefix before the damage: every chunk after it as well
    assert report.messages == len(whole.events) - chunk.messages
    assert report.damage.lost == chunk.messages
    again = read_recording(fixed)
    assert not again.damage.damaged and again.damage.complete
    assert len(again.events) == report.messages
    assert again.events[-1].data == whole.events[-1].data
    code, stdout, err = _run("recover", str(bad), "-o", str(tmp_path / "cli.mcap"))
    assert code == 0, err
    assert f"saved {report.messages} events" in stdout
    assert f"{chunk.messages} message(s) lost" in stdout


def test_recover_keeps_the_quarantine(tmp_path: Path) -> None:
    out, _ = _recorded_with_a_bad_body(tmp_path)
    fixed = tmp_path / "fixed.mcap"
    recover(out, fixed)
    assert read_recording(fixed).damage.quarantined == 2


def test_a_truncated_recording_is_no_damage(tmp_path: Path) -> None:
    src = GOLDEN / "puzzle-session.mcap"
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src.read_bytes()[: src.stat().st_size * 2 // 3])
    got = read_recording(cut)
    assert not got.damage.damaged and not got.damage.complete
    assert 0 < len(got.events) < len(read_recording(src).events)
    assert len(list(iter_recorded(cut))) == len(got.events)
    for args in (["inspect", str(cut)], ["view", str(cut), "-o", str(tmp_path / "c.rrd")]):
        code, _, err = _run(*args)
        assert code == 0 and "ends early" in err and "is damaged" not in err, err


def test_damage_in_a_recording_cut_short_is_still_damage(tmp_path: Path) -> None:
    """A recorder killed mid-write, and a chunk of the file changed besides."""
    src = GOLDEN / "load-session.mcap"
    bad = tmp_path / "bad.mcap"
    _flip(src, bad, chunk=1)
    bad.write_bytes(bad.read_bytes()[: _chunk_offsets(src)[-1][0] + 10])
    d = read_recording(bad).damage
    assert not d.complete and d.damaged
    assert [c.offset for c in d.chunks] == [_chunk_offsets(src)[1][0]]
    assert d.chunks[0].messages  # from the message indexes written after the chunk


def test_flips_anywhere_are_never_silent(tmp_path: Path) -> None:
    """Five bytes flipped at random places: the reader never raises, and either says the
    file is damaged or reads exactly the events of the original."""
    import random

    src = GOLDEN / "load-session.mcap"
    data = src.read_bytes()
    whole = [r.data for r in read_recording(src).events]
    bad = tmp_path / "bad.mcap"
    for trial in range(40):
        rng = random.Random(trial)
        copy = bytearray(data)
        for _ in range(5):
            copy[rng.randrange(8, len(copy) - 8)] ^= 1 << rng.randrange(8)
        bad.write_bytes(bytes(copy))
        got = read_recording(bad)
        assert got.damage.damaged or [r.data for r in got.events] == whole, trial


def test_an_envelope_on_someone_elses_key_is_quarantined(tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    rec = Recorder("s1", out, BusConfig())
    hello = Envelope("s1", "a", 0, 0, AgentHello("a", "load", {}, 0, "v"))
    sample = Envelope("s1", "a", 1, 1, LoadSample(1, bytes(8)))
    with open(out, "wb") as f:
        rec._store = store = McapStore(f)
        rec._handle((hello.key, encode(hello), time.time_ns()))
        rec._handle(("jisa/s1/mallory/load_sample", encode(sample), time.time_ns()))
        store.finish()
    assert rec.stats.quarantined == 1
    assert rec.sources["a"].next_seq == 1  # the forged seq 1 is not a's
