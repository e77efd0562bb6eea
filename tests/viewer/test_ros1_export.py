"""`jisa export --ros1`: a recording (or a laser log) as a ROS 1 bag. The messages are the
ROS 2 export's, field by field (ROS 1's header `seq` and log message aside); ROS 1's own
rosbag reads every message, with the MD5 sums of the installed message packages and the
maps and /tf_static latched; `jisa slam run` reads it as it reads the ROS 2 bag."""

from __future__ import annotations

import json
import subprocess
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from agents.sim.rosbag import read_rosbag
from coordinator.cli.export import export
from coordinator.session import slam_experiment as experiment
from tests.conftest import ROS1_REFERENCE
from tests.ros_messages import assert_same_fields, read_topics
from tests.slam.conftest import shared_freiburg
from tests.viewer.recordings import slam_recording
from viewer.ros1 import LOG_LEVELS
from viewer.ros2 import LATCHED

app = typer.Typer()
app.command()(export)


def _run(*args: str) -> Any:
    return CliRunner().invoke(app, list(args))


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("ros1")
    mcap = root / "slam.mcap"
    slam_recording(mcap, session="slamros1")
    res = _run(str(mcap), "--ros1", "-o", str(root / "slam.bag"))
    assert res.exit_code == 0, res.output
    assert "as a ROS 1 bag of" in res.output
    assert _run(str(mcap), "--ros2", "-o", str(root / "ros2")).exit_code == 0
    return root / "slam.bag", root / "ros2"


def test_the_ros1_bag_holds_the_ros2_exports_messages(bags: tuple[Path, Path]) -> None:
    one, two = read_topics(bags[0]), read_topics(bags[1])
    assert {t: len(r) for t, r in one.items()} == {t: len(r) for t, r in two.items()}
    for topic, rows in one.items():
        for k, ((kind, t, msg), (kind2, t2, msg2)) in enumerate(zip(rows, two[topic],
                                                                    strict=True)):
            assert t == t2, topic
            if topic == "/rosout":
                assert (kind, kind2) == ("rosgraph_msgs/msg/Log", "rcl_interfaces/msg/Log")
                assert (msg.name, msg.msg, msg.header.stamp) == (msg2.name, msg2.msg,
                                                                 msg2.stamp)
                assert msg.level == LOG_LEVELS[msg2.level]
            else:
                assert kind == kind2, topic
                assert_same_fields(msg, msg2, f"{topic}@{t}", skip=("seq",))
            if hasattr(msg, "header"):
                assert msg.header.seq == k  # numbered per topic


def test_ros1s_own_rosbag_reads_every_message(bags: tuple[Path, Path],
                                             ros1_python: str) -> None:
    done = subprocess.run([ros1_python, str(ROS1_REFERENCE), "read", str(bags[0])],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout)
    ours = read_topics(bags[0])
    assert Counter(m["topic"] for m in seen["messages"]) == {t: len(r) for t, r in ours.items()}
    for c in seen["connections"]:
        assert c["md5_installed"], c  # what rosbag play announces, subscribers check
        assert c["latching"] == ("1" if c["topic"] in LATCHED else ""), c
    # the values: scans (inf for no return), the fused map, the log's levels
    by_topic = defaultdict(list)
    for m in seen["messages"]:
        by_topic[m["topic"]].append(m["msg"])
    for got, (_, _, want) in zip(by_topic["/scan"], ours["/scan"], strict=True):
        ranges = [float(v) for v in got["ranges"]]
        assert np.array_equal(np.array(ranges, np.float32), want.ranges)
        assert got["header"]["frame_id"] == "laser"
    last = by_topic["/map"][-1]
    assert np.array_equal(np.array(last["data"], np.int8), ours["/map"][-1][2].data)
    assert (last["info"]["width"], last["info"]["height"]) == (
        ours["/map"][-1][2].info.width, ours["/map"][-1][2].info.height)
    assert {m["level"] for m in by_topic["/rosout"]} <= set(LOG_LEVELS.values())


def test_the_puzzle_session_as_a_ros1_bag(tmp_path: Path, ros1_python: str) -> None:
    """No SLAM topics; the log, the events and the puzzle views (CompressedImage), read
    by ROS 1's rosbag as rosbags reads them."""
    golden = Path(__file__).resolve().parents[1] / "golden" / "puzzle-session.mcap"
    out = tmp_path / "puzzle.bag"
    assert _run(str(golden), "--ros1", "-o", str(out)).exit_code == 0
    done = subprocess.run([ros1_python, str(ROS1_REFERENCE), "read", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout)
    ours = read_topics(out)
    assert all(c["md5_installed"] for c in seen["connections"])
    views = [t for t in ours if t.startswith("/puzzle/")]
    assert any(t.endswith("/assembly") for t in views)
    for topic in views:
        got = [m["msg"] for m in seen["messages"] if m["topic"] == topic]
        assert [bytes(m["data"]) for m in got] == [bytes(m.data) for _, _, m in ours[topic]]
        assert {m["format"] for m in got} == {"jpeg"}


def test_jisa_slam_run_reads_the_ros1_bag_as_the_ros2_bag(bags: tuple[Path, Path]) -> None:
    one = read_rosbag(bags[0], truth_topic="/slam/truth/pose")
    two = read_rosbag(bags[1], truth_topic="/slam/truth/pose")
    assert (one.format, two.format) == ("rosbag1", "rosbag2")
    assert one.notes == two.notes == [] and one.offset_source == "/tf_static"
    for a, b in zip(one.log.scans, two.log.scans, strict=True):
        assert a.stamp_ns == b.stamp_ns and np.array_equal(a.odom, b.odom)
        assert np.array_equal(a.ranges, b.ranges, equal_nan=True)
    runs = [experiment.run_rosbag(r, "bag", 10, seed=1) for r in (one, two)]
    assert runs[0].figures["digest"] == runs[1].figures["digest"]


def test_a_laser_log_as_a_ros1_bag(tmp_path: Path, ros1_python: str) -> None:
    log = shared_freiburg()
    res = _run(str(log), "--ros1", "-o", str(tmp_path / "log.bag"))
    assert res.exit_code == 0, res.output
    assert "as a ROS 1 bag of 1169 messages on 5 topics" in res.output
    assert _run(str(log), "--ros2", "-o", str(tmp_path / "log2")).exit_code == 0
    one = read_rosbag(tmp_path / "log.bag", truth_topic="/slam/truth/pose")
    two = read_rosbag(tmp_path / "log2", truth_topic="/slam/truth/pose")
    assert len(one.log.scans) == len(two.log.scans) == 292
    for a, b in zip(one.log.scans, two.log.scans, strict=True):
        assert a.stamp_ns == b.stamp_ns and np.array_equal(a.ranges, b.ranges, equal_nan=True)
    assert np.array_equal(one.log.ground_truth, two.log.ground_truth)  # type: ignore[arg-type]
    done = subprocess.run([ros1_python, str(ROS1_REFERENCE), "read", str(tmp_path / "log.bag")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert len(json.loads(done.stdout)["messages"]) == 1169


@pytest.mark.parametrize(("out", "message"), [
    ("x.mcap", "the output file must end in .bag"),
    ("exists.bag", "exists; a bag is written new"),
])
def test_bad_output_is_one_line(tmp_path: Path, out: str, message: str) -> None:
    (tmp_path / "exists.bag").write_bytes(b"")
    res = _run(str(tmp_path / "s.mcap"), "--ros1", "-o", str(tmp_path / out))
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1 and message in lines[0], res.output
    res = _run(str(tmp_path / "s.mcap"), "--ros1", "--ros2", "-o", str(tmp_path / "a.bag"))
    assert res.exit_code == 2 and "give one format, not --ros2 and --ros1" in res.output


def test_a_full_disk_is_one_line_and_leaves_no_bag(bags: tuple[Path, Path],
                                                   small_disk: Path) -> None:
    out = small_disk / "slam.bag"  # the session's bag takes about 820 KiB
    res = _run(str(bags[0].with_suffix(".mcap")), "--ros1", "-o", str(out))
    lines = res.output.strip().splitlines()
    assert res.exit_code == 1 and len(lines) == 1, res.output
    assert "No space left on device" in lines[0]
    assert not out.exists()
