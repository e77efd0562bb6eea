"""`jisa view --live S --foxglove`: a real multi-process SLAM session served by the
viewer, a child of the launcher, to a real client of the Foxglove WebSocket protocol,
which checks the advertised channels (Foxglove's schemas, the export's), validates every
message it gets against its channel's schema and finds each in the export of the
session's recording; the last state sent again to a client that joins late; and the
command's one-line errors."""

from __future__ import annotations

import json
import socket
from collections import defaultdict
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import typer
from rich.console import Console
from typer.testing import CliRunner

from coordinator.cli.recording import view
from coordinator.session.launcher import VIEWER_ID, Launcher
from coordinator.session.processes import free_port
from coordinator.session.slam_scenarios import slam_scenario
from recorder.reader import read_recording
from tests.viewer.foxglove_client import FoxgloveClient, Received
from viewer.foxglove import encode, project, schema_of
from viewer.foxglove_live import LATCHED, FoxgloveServer

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "puzzle-session.mcap"

app = typer.Typer()
app.command()(view)


def _validated(got: Received) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """topic -> [(log time, message)]: every channel JSON with a JSON Schema, the one
    the export gives its schema name, and every message valid against it."""
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    for cid, c in got.channels.items():
        assert (c["encoding"], c["schemaEncoding"]) == ("json", "jsonschema"), c
        doc = json.loads(c["schema"])
        assert doc == schema_of(c["schemaName"]), c["topic"]
        jsonschema.Draft202012Validator.check_schema(doc)
        validators[cid] = jsonschema.Draft202012Validator(doc)
    by_topic: dict[str, list[tuple[int, dict[str, Any]]]] = defaultdict(list)
    for cid, log_time, payload in got.messages:
        data = json.loads(payload)
        validators[cid].validate(data)
        by_topic[got.channels[cid]["topic"]].append((log_time, data))
    return by_topic


def _stamp(ts: dict[str, int]) -> int:
    return ts["sec"] * 1_000_000_000 + ts["nsec"]


@pytest.mark.integration
def test_a_running_slam_session_served_to_a_foxglove_client(tmp_path: Path) -> None:
    port = free_port()
    client = FoxgloveClient(port).start()  # connects once the viewer's server is up
    launcher = Launcher(slam_scenario("jisa", sim_seconds=12.0), 3, tmp_path, "fox1",
                        console=Console(quiet=True),
                        live_view=["--foxglove", "--foxglove-port", str(port)])
    result = launcher.run()
    assert result.ok, result.reason
    assert client.wait(lambda got: got.closed, 30.0), "the server did not close on exit"
    got = client.stop()
    viewer_log = (tmp_path / "logs" / "viewer.log").read_text()
    [viewer] = [c for c in launcher.children if c.name == VIEWER_ID]
    assert viewer.exit_code == 0, viewer_log  # SIGTERM from the launcher: a clean stop
    assert viewer_log.startswith(f"Foxglove: open ws://127.0.0.1:{port} in Foxglove "
                                 "(Open connection > Foxglove WebSocket)\n"), viewer_log
    assert "events of session fox1 served to Foxglove" in viewer_log

    assert got.protocol == "foxglove.sdk.v1"
    assert got.server_info is not None and got.server_info["name"] == "jisa fox1"
    assert "time" in got.server_info["capabilities"]
    advertised = {c["topic"]: c["schemaName"] for c in got.channels.values()}
    for topic, schema in (("/slam/map/global", "foxglove.Grid"),
                          ("/slam/map/robot", "foxglove.Grid"),
                          ("/slam/robot/pose", "foxglove.PoseInFrame"),
                          ("/slam/truth/pose", "foxglove.PoseInFrame"),
                          ("/tf", "foxglove.FrameTransform"),
                          ("/slam/robot/scan", "foxglove.LaserScan"),
                          ("/log", "foxglove.Log"),
                          ("jisa/fox1/robot/slam_pose", "jisa.slam.pose")):
        assert advertised.get(topic) == schema, (topic, advertised)
    errors = [s for s in got.statuses if not s["message"].startswith("Unknown channel ID")]
    assert not errors, errors

    live = _validated(got)
    for topic in ("/slam/map/global", "/slam/robot/pose", "/tf", "/slam/robot/scan",
                  "/log", "jisa/fox1/robot/slam_pose"):
        assert live[topic], f"nothing received on {topic}"
    for topic, rows in live.items():
        for log_time, m in rows:  # log time: the simulated stamp the message carries
            stamp = m["stamp_ns"] if topic.startswith("jisa/") else _stamp(m["timestamp"])
            assert log_time == stamp, topic
    # the same projection as the export: what came live is in the recording's export,
    # in the same order (a client that subscribes late misses the first few). Not the
    # grids: the live view also sends the maps' last state at session.end, which the
    # file has only if no delta came after it
    exported: dict[str, list[tuple[int, dict[str, Any]]]] = defaultdict(list)
    for msg in project(read_recording(tmp_path / "session.mcap").envelopes):
        exported[msg.topic].append((msg.log_time_ns, json.loads(encode(msg))))
    for topic in ("/slam/robot/pose", "/tf", "/slam/robot/scan", "/slam/truth/pose",
                  "/slam/headset/pose", "/log"):
        rows = exported[topic]
        at = [rows.index(row) for row in live[topic]]  # ValueError: not in the export
        assert at == sorted(at), topic
    assert len(live["/slam/robot/pose"]) >= len(exported["/slam/robot/pose"]) - 5
    grid = live["/slam/map/global"][-1][1]
    assert grid["fields"] == [{"name": "occupancy", "offset": 0, "type": 2}]
    # the clock: simulated time, never going back, up to the session's end
    assert got.times and got.times == sorted(got.times)
    assert got.times[-1] >= max(t for rows in live.values() for t, _ in rows)


def test_a_client_that_joins_late_gets_the_last_state() -> None:
    """The golden puzzle session sent to a server nobody watches; a client that connects
    afterwards gets the last message of each latched channel (the puzzle images) and
    nothing of the others (the log, the events) until something new is sent."""
    sent = list(project(read_recording(GOLDEN).envelopes))
    last = {m.topic: m for m in sent if m.schema in LATCHED}
    assert {"/puzzle/puzzle1/solved", "/puzzle/puzzle2/assembly"} <= set(last)
    log_line = next(m for m in sent if m.topic == "/log")
    server = FoxgloveServer(port=0).start()
    try:
        for m in sent:
            server.send(m)
        assert server.url.startswith("ws://127.0.0.1:")
        client = FoxgloveClient(int(server.url.rpartition(":")[2]), connect_s=10.0).start()

        def answered(got: Received) -> bool:
            server.answer_subscriptions()  # (the follower's thread does this in the viewer)
            return {cid for cid, _, _ in got.messages} >= {
                c for c, ch in got.channels.items() if ch["topic"] in last} != set()

        assert client.wait(answered, 10.0), "no latched message"
        assert client.wait(lambda got: server.watched("/log"), 10.0)
        server.send(log_line)  # a happening is sent to whoever watches, once
        assert client.wait(lambda got: bool(got.on_topic("/log")), 10.0)
        got = client.stop()
    finally:
        server.stop()
    live = _validated(got)
    assert {t for t, rows in live.items() if rows} == {*last, "/log"}
    for topic, m in last.items():
        assert live[topic] == [(m.log_time_ns, json.loads(encode(m)))], topic
    assert live["/log"] == [(log_line.log_time_ns, log_line.data)]


def test_one_line_errors(tmp_path: Path) -> None:
    """Each refused before the bus is opened: the taken port, the bad host among them."""
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    cases = [
        (["--live", "s1", "--foxglove", "--foxglove-port", str(port)],
         f"cannot serve Foxglove on 127.0.0.1:{port}: Address already in use"),
        (["--live", "s1", "--foxglove", "--foxglove-port", "70000"],
         "--foxglove-port must be 0..65535"),
        (["--live", "s1", "--foxglove", "--foxglove-host", "no such host", "--foxglove-port",
          "0"], "cannot serve Foxglove on no such host:0"),
        ([str(GOLDEN), "--foxglove"], "give --live SESSION"),
        (["--live", "s1", "--foxglove", "-o", str(tmp_path / "x.rrd")], "not with -o"),
        (["--live", "s1", "--foxglove", "--spawn"], "not with -o, --url or --spawn"),
        (["--live", "s1", "--foxglove-port", "9000", "--spawn"],
         "--foxglove-port applies to --foxglove"),
        (["--live", "no/such", "--foxglove"], "--live"),
    ]
    try:
        for args, needle in cases:
            res = CliRunner().invoke(app, args)
            assert res.exit_code == 2, (args, res.output)
            lines = res.output.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], \
                (args, res.output)
    finally:
        taken.close()
