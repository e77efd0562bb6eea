"""`jisa info` lists a recording like `mcap info` does: its channels with the counts the
file's own index holds, its session and agents, and what of it is cut or damaged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from mcap.reader import make_reader
from typer.testing import CliRunner

from bus_schema import decode_header
from coordinator.cli import recording
from recorder.info import recording_info
from recorder.mcap_store import McapStore
from recorder.reader import iter_recorded, scan

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
LOAD = GOLDEN / "load-session.mcap"
runner = CliRunner()


def _app() -> typer.Typer:
    """`info` alone, as `jisa info` (registered in the command line's app module)."""
    app = typer.Typer()
    app.command("info")(recording.info)

    @app.callback()
    def _root() -> None:
        """jisa"""

    return app


def _info(*args: str) -> tuple[int, str, str]:
    res = runner.invoke(_app(), ["info", *args], env={"COLUMNS": "200"})
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res.exit_code, res.stdout, res.stderr


def _mcap_counts(path: Path) -> dict[str, int]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = summary.statistics.channel_message_counts
    return {ch.topic: counts.get(cid, 0) for cid, ch in summary.channels.items()}


@pytest.mark.parametrize("name", ["load-session.mcap", "puzzle-session.mcap"])
def test_info_lists_every_channel_with_the_index_counts(name: str, tmp_path: Path) -> None:
    path = GOLDEN / name
    out = tmp_path / "info.json"
    code, stdout, _ = _info(str(path), "--json", str(out))
    assert code == 0, stdout
    expected = _mcap_counts(path)
    data = json.loads(out.read_text())
    assert {c["topic"]: c["messages"] for c in data["channels"]} == expected
    assert data["messages"] == sum(expected.values()) and data["indexed"] is True
    session = data["session"]
    assert session == f"golden-{name.split('-')[0]}"
    rows = {line.split("│")[1].strip(): line.split("│")[2].strip()
            for line in stdout.splitlines() if line.count("│") >= 5}
    for topic, n in expected.items():
        assert rows[topic.removeprefix(f"jisa/{session}/")] == str(n), topic
    assert f"session {session} (scenario {name.split('-')[0]}" in stdout
    assert "chunk(s) (zstd), indexed" in stdout and "damaged" not in stdout
    # the agents, with their kinds from the session metadata and their events counted
    agents = {a["id"]: a for a in data["agents"]}
    for a in agents.values():
        assert a["events"] == sum(n for t, n in expected.items()
                                  if t.split("/")[2] == a["id"])
    envs = [r.envelope for r in iter_recorded(path)]
    assert data["sim_end_s"] == max(e.stamp_ns for e in envs) / 1e9
    assert data["sim_start_s"] == min(e.stamp_ns for e in envs) / 1e9
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert data["chunks"] == len(summary.chunk_indexes) == summary.statistics.chunk_count
    assert data["wall_duration_s"] == pytest.approx(
        (summary.statistics.message_end_time - summary.statistics.message_start_time) / 1e9)


def test_info_kinds_of_the_golden_load_agents() -> None:
    info = recording_info(LOAD)
    assert {(a.id, a.kind) for a in info.agents} >= {
        ("load1", "load"), ("load2", "load"), ("asker", "asker"), ("supervisor", "echo")}
    assert (info.scenario, info.seed) == ("load", 1)
    assert {c.schema for c in info.channels} >= {"jisa.agent.hello", "jisa.load.sample"}
    assert {c.encoding for c in info.channels} == {"msgpack"}


def test_info_json_round_trips(tmp_path: Path) -> None:
    out = tmp_path / "info.json"
    code, _, _ = _info(str(LOAD), "--json", str(out))
    assert code == 0
    written = json.loads(out.read_text())
    assert written == json.loads(json.dumps(recording_info(LOAD).to_json()))
    assert written["damage"]["damaged"] is False and written["damage"]["complete"] is True


def test_info_on_a_cut_file_says_so_and_counts_what_is_there(tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(LOAD.read_bytes()[: LOAD.stat().st_size // 2])
    out = tmp_path / "cut.json"
    code, stdout, _ = _info(str(cut), "--json", str(out))
    assert code == 0, stdout
    assert "not indexed" in stdout and "cut short" in stdout and "jisa recover" in stdout
    data = json.loads(out.read_text())
    raw = scan(cut)
    assert data["indexed"] is False and data["damage"]["complete"] is False
    assert data["messages"] == len(raw.all_messages) > 0
    assert 0 < data["chunks"] < recording_info(LOAD).chunks
    assert data["session"] == "golden-load"


def test_info_on_a_file_cut_before_its_first_chunk(tmp_path: Path) -> None:
    cut = tmp_path / "cut30.mcap"
    cut.write_bytes(LOAD.read_bytes()[:30])
    code, stdout, _ = _info(str(cut))
    assert code == 1
    assert "cut short" in stdout and "holds no message" in stdout


def _damaged_copy(tmp_path: Path) -> Path:
    """The golden load session with bytes flipped inside its fourth chunk."""
    data = bytearray(LOAD.read_bytes())
    with open(LOAD, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ci = summary.chunk_indexes[3]
    mid = ci.chunk_start_offset + ci.chunk_length // 2
    for k in range(8):
        data[mid + k] ^= 0xFF
    bad = tmp_path / "damaged.mcap"
    bad.write_bytes(bytes(data))
    return bad


def test_info_on_a_damaged_file_names_the_damage(tmp_path: Path) -> None:
    bad = _damaged_copy(tmp_path)
    out = tmp_path / "damaged.json"
    code, stdout, _ = _info(str(bad), "--json", str(out))
    assert code == 1
    assert "damaged:" in stdout and "CRC mismatch" in stdout and "readable" in stdout
    data = json.loads(out.read_text())
    assert data["damage"]["damaged"] is True and data["damage"]["lost"] > 0
    lost = sum(c["messages"] - c["readable"] for c in data["channels"])
    assert lost == data["damage"]["lost"]
    assert {c["topic"]: c["messages"] for c in data["channels"]} == _mcap_counts(LOAD)


def test_info_counts_quarantined_messages(tmp_path: Path) -> None:
    path = tmp_path / "quarantined.mcap"
    with open(path, "wb") as f:
        store = McapStore(f)
        for r in iter_recorded(LOAD):
            store.write(r.topic, decode_header(r.data), r.data, r.log_time_ns)
        store.quarantine("jisa/golden-load/intruder/help_request", b"\x01junk", "a bad body",
                         r.log_time_ns)
        store.finish()
    code, stdout, _ = _info(str(path))
    assert code == 0, stdout
    assert "1 quarantined" in stdout and "a bad body" in stdout
    info = recording_info(path)
    assert info.quarantined == 1 and info.events == info.messages - 1


@pytest.mark.parametrize(("args", "message"), [
    (["{dir}/nope.mcap"], "no such file"),
    (["{dir}/notes.mcap"], "is not an MCAP recording"),
    ([str(LOAD), "--json", "/proc/x.json"], "cannot write there: /proc is a virtual file"),
    ([str(LOAD), "--json", "{dir}"], "is a directory"),
])
def test_info_refuses_bad_arguments_with_one_line(tmp_path: Path, args: list[str],
                                                  message: str) -> None:
    (tmp_path / "notes.mcap").write_text("not a recording\n")
    code, _, err = _info(*[a.format(dir=tmp_path) for a in args])
    assert code == 2 and message in err, err
    assert len(err.strip().splitlines()) == 1, err
