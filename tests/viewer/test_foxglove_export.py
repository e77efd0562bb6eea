"""`jisa export --foxglove`: the golden puzzle recording and a short SLAM session
exported, read back with the `mcap` library: every channel JSON with a JSON Schema that
each of its messages validates against, the maps on `foxglove.Grid` with the recorded
geometry and cells, the poses on `foxglove.PoseInFrame`, the log on `foxglove.Log`, the
puzzle images on `foxglove.CompressedImage`, log times the simulated stamps; and the
command's one-line errors."""

from __future__ import annotations

import base64
import json
import math
import shutil
from collections import defaultdict
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
import typer
from mcap.reader import make_reader
from typer.testing import CliRunner

from bus_schema.slam import SlamMapDelta, SlamPose, SlamScan, SlamTruth
from coordinator.cli.export import export
from recorder.reader import read_recording
from tests.viewer.recordings import slam_recording
from viewer.foxglove import SCHEMAS

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "puzzle-session.mcap"

app = typer.Typer()
app.command()(export)


def _run(*args: str) -> Any:
    return CliRunner().invoke(app, list(args))


def _read(path: Path) -> dict[str, list[tuple[str, int, dict[str, Any]]]]:
    """topic -> [(schema name, log time, message)]; checks every channel's encodings and
    validates every message against its channel's schema."""
    by_topic: dict[str, list[tuple[str, int, dict[str, Any]]]] = defaultdict(list)
    validators: dict[int, Any] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert channel.message_encoding == "json", channel.topic
            assert schema is not None and schema.encoding == "jsonschema", channel.topic
            assert schema.data, channel.topic
            if schema.id not in validators:
                doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(doc)
                validators[schema.id] = jsonschema.Draft202012Validator(doc)
            data = json.loads(message.data)
            validators[schema.id].validate(data)
            by_topic[channel.topic].append((schema.name, message.log_time, data))
    return by_topic


def _stamp(ts: dict[str, int]) -> int:
    return ts["sec"] * 1_000_000_000 + ts["nsec"]


def test_the_foxglove_schemas_are_json_schemas() -> None:
    for name, doc in SCHEMAS.items():
        jsonschema.Draft202012Validator.check_schema(doc)
        assert doc["title"] == name


def test_golden_puzzle_session(tmp_path: Path) -> None:
    out = tmp_path / "fox.mcap"
    res = _run(str(GOLDEN), "--foxglove", "-o", str(out))
    assert res.exit_code == 0, res.output
    topics = _read(out)
    events = read_recording(GOLDEN).envelopes
    assert {n for rows in topics.values() for n, _, _ in rows} >= {
        "foxglove.Log", "foxglove.CompressedImage"}
    # the log: requests as warnings, named by their source, at their simulated time
    logs = topics["/log"]
    assert {n for n, _, _ in logs} == {"foxglove.Log"}
    assert any(m["level"] == 3 and "asks for help" in m["message"] for _, _, m in logs)
    assert any("answered" in m["message"] for _, _, m in logs)
    assert all(t == _stamp(m["timestamp"]) for _, t, m in logs)
    # the puzzles: assembly, review and solution as JPEG
    for agent in ("puzzle1", "puzzle2"):
        for what in ("assembly", "review", "solved"):
            rows = topics[f"/puzzle/{agent}/{what}"]
            assert rows and {n for n, _, _ in rows} == {"foxglove.CompressedImage"}
            for _, _, m in rows:
                assert m["format"] == "jpeg"
                assert base64.b64decode(m["data"])[:3] == b"\xff\xd8\xff"
    # every event as itself, on its recorded topic, log time = simulated stamp
    raw = [m for topic, rows in topics.items() if topic.startswith("jisa/")
           for _, t, m in rows if t == m["stamp_ns"]]
    assert len(raw) == len(events)
    assert sorted((m["source"], m["seq"]) for m in raw) == sorted(e.id for e in events)


@pytest.mark.integration
def test_slam_session(tmp_path: Path) -> None:
    mcap = tmp_path / "slam.mcap"
    events = slam_recording(mcap)
    out = tmp_path / "fox.mcap"
    res = _run(str(mcap), "--foxglove", "-o", str(out))
    assert res.exit_code == 0, res.output
    topics = _read(out)
    deltas: dict[str, list[tuple[int, SlamMapDelta]]] = defaultdict(list)
    for e in events:
        if isinstance(e.body, SlamMapDelta):
            deltas[e.body.layer].append((e.stamp_ns, e.body))
    assert {"robot", "global"} <= set(deltas)
    for layer, des in deltas.items():
        rows = topics[f"/slam/map/{layer}"]
        assert rows and {n for n, _, _ in rows} == {"foxglove.Grid"}
        # a full grid at every keyframe, between them at most one a simulated second
        keyframes = sum(d.keyframe for _, d in des)
        span_s = (des[-1][0] - des[0][0]) / 1e9
        assert keyframes <= len(rows) <= keyframes + math.ceil(span_s) + 2
        # the recorded geometry, the recorded cells
        grid = None
        for _, d in des:
            grid = d.fold(grid)
        last = des[-1][1]
        for _, t, m in rows:
            assert t == _stamp(m["timestamp"])
            assert m["frame_id"] == "map"
            assert m["pose"]["position"] == {"x": last.x0, "y": last.y0, "z": 0.0}
            assert m["pose"]["orientation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
            assert m["cell_size"] == {"x": last.delta, "y": last.delta}
            assert m["column_count"] == last.cols
            assert m["fields"] == [{"name": "occupancy", "offset": 0, "type": 2}]  # INT8
            data = base64.b64decode(m["data"])
            assert len(data) // m["row_stride"] == last.rows and m["cell_stride"] == 1
        _, t, m = rows[-1]
        assert t == des[-1][0]
        cells = np.frombuffer(base64.b64decode(m["data"]), np.int8)
        assert grid is not None
        np.testing.assert_array_equal(cells.reshape(last.rows, last.cols), grid)
    # poses: the estimate, the truth and the headset, in the map frame
    poses = [(e.stamp_ns, e.body) for e in events if isinstance(e.body, SlamPose)]
    truths = [e for e in events if isinstance(e.body, SlamTruth)]
    for topic, n in (("/slam/robot/pose", len(poses)), ("/slam/truth/pose", len(truths)),
                     ("/slam/headset/pose", len(truths))):
        assert len(topics[topic]) == n > 0
        assert {s for s, _, _ in topics[topic]} == {"foxglove.PoseInFrame"}
    for (stamp, pose), (_, t, m) in zip(poses, topics["/slam/robot/pose"], strict=True):
        x, y, theta = pose.pose
        q = m["pose"]["orientation"]
        assert t == stamp
        assert (m["pose"]["position"]["x"], m["pose"]["position"]["y"]) == (x, y)
        assert (q["x"], q["y"]) == (0.0, 0.0)
        assert math.isclose(math.atan2(2 * q["z"] * q["w"], 1 - 2 * q["z"] ** 2),
                            math.atan2(math.sin(theta), math.cos(theta)), abs_tol=1e-9)
    # the robot's frame at each estimate, and the scan the estimate was made from in it
    scans = {e.body.scan: e.body for e in events if isinstance(e.body, SlamScan)}
    assert len(topics["/tf"]) == len(poses)
    assert {n for n, _, _ in topics["/tf"]} == {"foxglove.FrameTransform"}
    for (stamp, pose), (_, t, m) in zip(poses, topics["/tf"], strict=True):
        assert t == stamp and (m["parent_frame_id"], m["child_frame_id"]) == ("map", "robot")
        assert (m["translation"]["x"], m["translation"]["y"]) == tuple(pose.pose[:2])
    shown = topics["/slam/robot/scan"]
    assert {n for n, _, _ in shown} == {"foxglove.LaserScan"}
    assert len(shown) == sum(p.scan in scans for _, p in poses) > 0
    for (_, t, m), (stamp, pose) in zip(shown, [(s, p) for s, p in poses
                                                 if p.scan in scans], strict=True):
        scan = scans[pose.scan]
        assert t == stamp and m["frame_id"] == "robot"
        assert m["ranges"] == np.asarray(scan.ranges, np.float64).tolist()
        assert m["start_angle"] == scan.angle_min
        assert math.isclose(m["end_angle"], scan.angle_min
                            + (len(m["ranges"]) - 1) * scan.angle_step)
        assert m["intensities"] == [float(r < scan.max_range) for r in m["ranges"]]
    assert {n for n, _, _ in topics["/log"]} == {"foxglove.Log"}
    # no map delta as itself: the grids carry them
    assert not any(t.endswith("/slam_map_delta") for t in topics)


def test_one_line_errors(tmp_path: Path) -> None:
    out = tmp_path / "fox.mcap"
    not_mcap = tmp_path / "notes.mcap"
    not_mcap.write_text("hello\n")
    a_dir = tmp_path / "dir.mcap"
    a_dir.mkdir()
    cases = [
        ([str(tmp_path / "missing.mcap"), "--foxglove", "-o", str(out)], "no such file"),
        ([str(not_mcap), "--foxglove", "-o", str(out)], "not an MCAP recording"),
        ([str(GOLDEN), "--foxglove", "-o", str(tmp_path / "nowhere" / "f.mcap")],
         "no such directory"),
        ([str(GOLDEN), "--foxglove", "-o", str(a_dir)], "is a directory"),
        ([str(GOLDEN), "-o", str(out)], "--foxglove"),
        ([str(GOLDEN), "--foxglove", "-o", str(tmp_path / "f.rrd")], "must end in .mcap"),
        ([str(GOLDEN), "--foxglove", "-o", str(GOLDEN)], "the recording itself"),
    ]
    for args, needle in cases:
        res = _run(*args)
        assert res.exit_code == 2, (args, res.output)
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], \
            (args, res.output)
    assert not out.exists()


def test_a_damaged_recording_is_refused(tmp_path: Path) -> None:
    broken = tmp_path / "broken.mcap"
    shutil.copy(GOLDEN, broken)
    with open(GOLDEN, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]  # type: ignore[union-attr]
    data = bytearray(broken.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    broken.write_bytes(bytes(data))
    out = tmp_path / "fox.mcap"
    res = _run(str(broken), "--foxglove", "-o", str(out))
    assert res.exit_code == 1 and "is damaged" in res.output, res.output
    assert not out.exists()
    res = _run(str(broken), "--foxglove", "-o", str(out), "--allow-damaged")
    assert res.exit_code == 0, res.output
    assert _read(out)["/log"]
