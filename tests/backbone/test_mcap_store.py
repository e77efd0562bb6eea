"""MCAP written by our store opens with the mcap library's own reader, lists every
channel and schema, and reads back the exact bytes."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from bus_schema import Envelope, decode_header, encode
from bus_schema.events import AgentHello, HelpRequest, LoadSample
from recorder.mcap_store import McapStore
from recorder.reader import iter_recorded, scan, session_metadata
from recorder.recover import recover


def _events() -> list[Envelope]:
    evs: list[Envelope] = [Envelope("s1", "a", 0, 0, AgentHello("a", "load", {"x": 1}, 3, "v"))]
    evs += [Envelope("s1", "a", i + 1, i, LoadSample(i, bytes(50))) for i in range(500)]
    evs += [Envelope("s1", "b", 0, 9, HelpRequest("r", "b", "t", "m", 0.5, 1.0, "wait", 0,
                                                  True))]
    return evs


def _write(path: Path, finish: bool = True) -> list[bytes]:
    datas = []
    f = open(path, "wb")  # noqa: SIM115
    store = McapStore(f, chunk_size=4096)
    store.add_metadata({"session": "s1", "seed": 3, "agents": ["a", "b"]})
    for i, env in enumerate(_events()):
        data = encode(env)
        datas.append(data)
        store.write(env.key, decode_header(data), data, 1000 + i)
    if finish:
        store.finish()
    else:
        store.flush()
    f.close()
    return datas


def test_mcap_summary_and_read_back(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    datas = _write(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"jisa/s1/a/agent_hello", "jisa/s1/a/load_sample",
                          "jisa/s1/b/help_request"}
        names = {s.name for s in summary.schemas.values()}
        assert names == {"jisa.agent.hello", "jisa.load.sample", "jisa.help.request"}
        assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
        assert all(c.message_encoding == "msgpack" for c in summary.channels.values())
        assert summary.statistics is not None and summary.statistics.message_count == 502
        by_topic = {summary.channels[cid].topic: n
                    for cid, n in summary.statistics.channel_message_counts.items()}
        assert by_topic["jisa/s1/a/load_sample"] == 500
        schema = json.loads(next(iter(summary.schemas.values())).data)
        assert schema["type"] == "object" and "body" in schema["properties"]
        msgs = [m for _, _, m in reader.iter_messages(log_time_order=False)]
        assert [m.sequence for m in msgs[:3]] == [0, 1, 2]
        assert [m.data for m in msgs] == datas
    got = list(iter_recorded(path))
    assert [r.data for r in got] == datas
    assert got[5].envelope.body == LoadSample(4, bytes(50))
    assert session_metadata(scan(path)) == {"session": "s1", "seed": 3, "agents": ["a", "b"]}


def test_recover_truncated_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.mcap"
    datas = _write(path, finish=False)
    size = path.stat().st_size
    with open(path, "r+b") as f:  # tear the last bytes off, as a crash mid-write would
        f.truncate(int(size * 0.7))
    raw = scan(path)
    assert not raw.complete
    fixed = tmp_path / "fixed.mcap"
    report = recover(path, fixed)
    assert not report.was_complete
    assert 0 < report.messages < len(datas)  # the chunks before the tear survive
    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == report.messages
    assert [r.data for r in iter_recorded(fixed)] == datas[: report.messages]
    assert session_metadata(scan(fixed))["seed"] == 3
