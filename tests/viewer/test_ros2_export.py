"""`jisa export --ros2`: a short SLAM session and the golden puzzle recording written as
ROS 2 bags and read back with `rosbags`: the topics and types of `viewer/ros2.py`, the
grids with the recorded geometry and cells, the tf tree putting the robot at its
estimate, the scans as REP 117 says (misses +inf), the latched topics transient local;
the bag read back by `jisa slam run` (the round trip); and the command's one-line
errors."""

from __future__ import annotations

import itertools
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer
from mcap.reader import make_reader
from rosbags.interfaces import QosDurability
from rosbags.rosbag2 import Reader
from typer.testing import CliRunner

from agents.sim.rosbag import RosbagError, read_rosbag, yaw_of_quaternion
from bus_schema import Envelope
from bus_schema.slam import SlamMapDelta, SlamPose, SlamScan, SlamTrajectory, SlamTruth
from coordinator.cli.app import app as jisa_app
from coordinator.cli.export import export
from recorder.reader import read_recording
from tests.ros_messages import assert_same_fields, read_topics
from tests.viewer.recordings import slam_recording
from viewer.log_lines import log_line
from viewer.ros2 import map_to_odom

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "puzzle-session.mcap"

app = typer.Typer()
app.command()(export)


def _run(*args: str) -> Any:
    return CliRunner().invoke(app, list(args))


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _yaw(q: Any) -> float:
    return yaw_of_quaternion(q.x, q.y, q.z, q.w)


def _compose(a: tuple[float, float, float], b: tuple[float, float, float]
             ) -> tuple[float, float, float]:
    c, s = math.cos(a[2]), math.sin(a[2])
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Envelope], Path, Path]:
    root = tmp_path_factory.mktemp("ros2")
    mcap = root / "slam.mcap"
    events = slam_recording(mcap, session="slamros")
    bag = root / "bag"
    res = _run(str(mcap), "--ros2", "-o", str(bag))
    assert res.exit_code == 0, res.output
    assert "ROS 2 bag" in res.output
    return events, mcap, bag


@pytest.mark.integration
def test_the_bag_holds_the_session(session: tuple[list[Envelope], Path, Path]) -> None:
    events, _, bag = session
    topics = read_topics(bag)
    types = {topic: {t for t, _, _ in rows} for topic, rows in topics.items()}
    results = [e.body for e in events if isinstance(e.body, SlamTrajectory)]
    assert types.pop("/slam/robot/path", None) == ({"nav_msgs/msg/Path"} if results else None)
    assert types == {
        "/tf_static": {"tf2_msgs/msg/TFMessage"}, "/tf": {"tf2_msgs/msg/TFMessage"},
        "/scan": {"sensor_msgs/msg/LaserScan"}, "/odom": {"nav_msgs/msg/Odometry"},
        "/map": {"nav_msgs/msg/OccupancyGrid"},
        "/slam/robot/map": {"nav_msgs/msg/OccupancyGrid"},
        "/slam/headset/map": {"nav_msgs/msg/OccupancyGrid"},
        "/slam/robot/pose": {"geometry_msgs/msg/PoseWithCovarianceStamped"},
        "/particlecloud": {"geometry_msgs/msg/PoseArray"},
        "/slam/truth/pose": {"geometry_msgs/msg/PoseStamped"},
        "/slam/headset/pose": {"geometry_msgs/msg/PoseStamped"},
        "/rosout": {"rcl_interfaces/msg/Log"}, "/jisa/events": {"std_msgs/msg/String"},
    }
    # every header stamp is the bag time, simulated time
    for topic, rows in topics.items():
        for _, t, msg in rows:
            if hasattr(msg, "header"):
                assert _ns(msg.header.stamp) == t, topic
            elif topic == "/rosout":
                assert _ns(msg.stamp) == t
    # every event but the map deltas as itself, the log as the log lines
    assert len(topics["/jisa/events"]) == sum(not isinstance(e.body, SlamMapDelta)
                                              for e in events)
    lines = [(e.source, line) for e in events if (line := log_line(e)) is not None]
    assert [(m.name, m.level, m.msg) for _, _, m in topics["/rosout"]] == [
        (name, {"DEBUG": 10, "INFO": 20, "WARNING": 30, "ERROR": 40}[level], text)
        for name, (level, text) in lines]
    assert len(lines) > 0

    # the grids: the recorded geometry and, last, the folded cells
    deltas: dict[str, list[tuple[int, SlamMapDelta]]] = defaultdict(list)
    for e in events:
        if isinstance(e.body, SlamMapDelta):
            deltas[e.body.layer].append((e.stamp_ns, e.body))
    assert {"robot", "headset", "global"} <= set(deltas)
    for layer, topic in (("global", "/map"), ("robot", "/slam/robot/map"),
                         ("headset", "/slam/headset/map")):
        des = deltas[layer]
        grid = None
        for _, d in des:
            grid = d.fold(grid)
        last = des[-1][1]
        rows = topics[topic]
        assert sum(d.keyframe for _, d in des) <= len(rows)
        for _, _, m in rows:
            assert m.header.frame_id == "map"
            assert (m.info.width, m.info.height) == (last.cols, last.rows)
            assert m.info.resolution == pytest.approx(last.delta, rel=1e-7)
            assert (m.info.origin.position.x, m.info.origin.position.y) == (last.x0, last.y0)
            assert _yaw(m.info.origin.orientation) == 0.0
        _, t, m = rows[-1]
        assert t == des[-1][0] and grid is not None
        np.testing.assert_array_equal(np.asarray(m.data).reshape(last.rows, last.cols), grid)

    # scans: float32 ranges, misses +inf, the recorded beam geometry
    scans = [e for e in events if isinstance(e.body, SlamScan)]
    assert len(topics["/scan"]) == len(topics["/odom"]) == len(scans) > 0
    for e, (_, t, m) in zip(scans, topics["/scan"], strict=True):
        b = e.body
        assert isinstance(b, SlamScan) and t == e.stamp_ns and m.header.frame_id == "laser"
        r = np.asarray(b.ranges)
        miss = r >= b.max_range
        assert np.array_equal(np.isinf(m.ranges), miss)
        assert np.array_equal(m.ranges[~miss], r[~miss].astype(np.float32))
        assert m.angle_min == np.float32(b.angle_min)
        assert m.angle_increment == np.float32(b.angle_step)
        assert m.range_max == np.float32(b.max_range)
    # odometry: the twist, over the time since the scan before, is the step between
    odom = [(t, m) for _, t, m in topics["/odom"]]
    assert [t for t, _ in odom] == [e.stamp_ns for e in scans]
    assert all(not np.any(m.pose.covariance) and not np.any(m.twist.covariance)
               for _, m in odom)
    first = odom[0][1].twist.twist
    assert (first.linear.x, first.linear.y, first.angular.z) == (0.0, 0.0, 0.0)
    moved = 0
    for (t0, a), (t1, b_) in itertools.pairwise(odom):
        p0 = (a.pose.pose.position.x, a.pose.pose.position.y, _yaw(a.pose.pose.orientation))
        v, dt = b_.twist.twist, (t1 - t0) * 1e-9
        x, y, th = _compose(p0, (v.linear.x * dt, v.linear.y * dt, v.angular.z * dt))
        assert (x, y) == pytest.approx((b_.pose.pose.position.x, b_.pose.pose.position.y),
                                       abs=1e-9)
        assert math.remainder(th - _yaw(b_.pose.pose.orientation), 2 * math.pi) == \
            pytest.approx(0.0, abs=1e-9)
        assert v.linear.z == v.angular.x == v.angular.y == 0.0
        moved += v.linear.x > 0.05
    assert moved > len(odom) // 2  # the robot drives forward most of the time

    # the tf tree puts base_link at the robot's estimate: map -> odom (T_mo, at the
    # estimate) after odom -> base_link (at the scan the estimate was made from)
    odom_at = {e.body.scan: e.body.odom for e in scans if isinstance(e.body, SlamScan)}
    poses = [e for e in events if isinstance(e.body, SlamPose)]
    assert len(topics["/slam/robot/pose"]) == len(poses)
    map_odom = [tf.transforms[0] for _, _, tf in topics["/tf"]
                if tf.transforms[0].header.frame_id == "map"]
    estimated = [e for e in poses if isinstance(e.body, SlamPose) and e.body.scan in odom_at]
    assert len(map_odom) == len(estimated) > 0
    for e, tf in zip(estimated, map_odom, strict=True):
        b = e.body
        assert isinstance(b, SlamPose) and tf.child_frame_id == "odom"
        t_mo = (tf.transform.translation.x, tf.transform.translation.y,
                _yaw(tf.transform.rotation))
        x, y, th = _compose(t_mo, tuple(float(v) for v in odom_at[b.scan]))  # type: ignore
        assert (x, y) == pytest.approx(tuple(b.pose[:2]), abs=1e-9)
        assert math.remainder(th - b.pose[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        assert t_mo == pytest.approx(map_to_odom(b.pose, odom_at[b.scan]), abs=1e-12)
    # the estimate's covariance in x, y, yaw of ROS's 6 x 6
    for e, (_, _, m) in zip(poses, topics["/slam/robot/pose"], strict=True):
        assert isinstance(e.body, SlamPose)
        cov = np.asarray(m.pose.covariance).reshape(6, 6)
        np.testing.assert_array_equal(cov[np.ix_([0, 1, 5], [0, 1, 5])], e.body.covariance)
        assert not cov[2:5].any() and not cov[:, 2:5].any()
    # the particles, where AMCL publishes its cloud
    clouds = [e.body.particles for e in poses if isinstance(e.body, SlamPose)
              and len(e.body.particles)]
    assert len(topics["/particlecloud"]) == len(clouds) > 0
    for cloud, (_, _, m) in zip(clouds, topics["/particlecloud"], strict=True):
        got = [(p.position.x, p.position.y, _yaw(p.orientation)) for p in m.poses]
        assert np.allclose(np.array(got)[:, :2], cloud[:, :2], atol=0)
        assert np.allclose(np.cos(np.array(got)[:, 2] - cloud[:, 2]), 1.0, atol=1e-12)
    truths = [e.body for e in events if isinstance(e.body, SlamTruth)]
    assert [(m.pose.position.x, m.pose.position.y) for _, _, m in topics["/slam/truth/pose"]
            ] == [tuple(t.robot[:2]) for t in truths]
    paths = [m for _, _, m in topics.get("/slam/robot/path", [])]
    assert [len(p.poses) for p in paths] == [len(r.poses) for r in results]

    # the maps and /tf_static offered latched, the rest volatile
    with Reader(bag) as reader:
        durability = {c.topic: c.ext.offered_qos_profiles[0].durability  # type: ignore
                      for c in reader.connections}
    assert {k for k, v in durability.items() if v == QosDurability.TRANSIENT_LOCAL} == {
        "/tf_static", "/map", "/slam/robot/map", "/slam/headset/map"}
    assert set(durability.values()) == {QosDurability.TRANSIENT_LOCAL, QosDurability.VOLATILE}
    # one MCAP file of the ros2 profile, zstd chunks, as the mcap library reads it
    (storage,) = bag.glob("*.mcap")
    with open(storage, "rb") as f:
        reader_ = make_reader(f)
        summary = reader_.get_summary()
        assert reader_.get_header().profile == "ros2" and summary is not None
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert sum(1 for _ in reader_.iter_messages()) == sum(map(len, topics.values()))


@pytest.mark.integration
def test_foxgloves_ros2_decoder_reads_every_message_alike(
        session: tuple[list[Envelope], Path, Path], tmp_path: Path) -> None:
    """An independent reader: the MCAP file decoded with Foxglove's ROS 2 decoder, which
    works from the message definitions the bag carries (as Foxglove opens a bag), gives
    every message on every topic as rosbags decodes it: the SLAM session's and the
    puzzle session's (its compressed images)."""
    from mcap_ros2.decoder import DecoderFactory

    puzzle = tmp_path / "puzzle"
    assert _run(str(GOLDEN), "--ros2", "-o", str(puzzle)).exit_code == 0
    for bag in (session[2], puzzle):
        ours = read_topics(bag)
        theirs: dict[str, list[tuple[str, int, Any]]] = defaultdict(list)
        with open(next(bag.glob("*.mcap")), "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for schema, channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=True):
                assert schema is not None and schema.encoding == "ros2msg"
                theirs[channel.topic].append((schema.name, message.log_time, decoded))
        assert {t: len(r) for t, r in theirs.items()} == {t: len(r) for t, r in ours.items()}
        for topic, rows in ours.items():
            for (kind, t, msg), (kind_, t_, msg_) in zip(rows, theirs[topic], strict=True):
                assert (kind, t) == (kind_, t_), topic
                assert_same_fields(msg, msg_, f"{topic}@{t}")
    assert any(t.endswith("/assembly") for t in read_topics(puzzle))


@pytest.mark.integration
def test_jisa_slam_run_reads_the_bag_back(session: tuple[list[Envelope], Path, Path]
                                          ) -> None:
    """The round trip: the session's scans, odometry and truth, as the bag reader gives
    them to the filter, and a `jisa slam run` on the bag."""
    events, _, bag = session
    got = read_rosbag(bag, truth_topic="/slam/truth/pose")
    assert got.offset_source == "/tf_static" and got.notes == []
    scans = [e for e in events if isinstance(e.body, SlamScan)]
    truths = {e.body.scan: e.body.robot for e in events if isinstance(e.body, SlamTruth)}
    assert len(got.log.scans) == len(scans)
    assert got.log.ground_truth is not None
    for e, s, gt in zip(scans, got.log.scans, got.log.ground_truth, strict=True):
        b = e.body
        assert isinstance(b, SlamScan) and s.stamp_ns == e.stamp_ns
        r = np.asarray(b.ranges)
        miss = r >= b.max_range
        assert np.array_equal(np.isinf(s.ranges), miss)
        assert np.array_equal(s.ranges[~miss], r[~miss].astype(np.float32).astype(np.float64))
        assert s.odom[:2].tolist() == list(b.odom[:2])
        assert math.remainder(s.odom[2] - b.odom[2], 2 * math.pi) == pytest.approx(0, abs=1e-12)
        assert gt[:2].tolist() == list(truths[b.scan][:2])
    res = CliRunner().invoke(jisa_app, ["slam", "run", str(bag), "--truth-topic",
                                        "/slam/truth/pose", "--particles", "10"])
    assert res.exit_code == 0, res.output
    ate = float(next(line.split(":")[1] for line in res.output.splitlines()
                     if line.strip().startswith("ate_rmse_m:")))
    assert ate < 0.1


def test_the_puzzle_session_is_its_log_events_and_views(tmp_path: Path) -> None:
    """No SLAM topics; the log, the events, and the puzzle views of the Foxglove export,
    the same JPEGs at the same times."""
    import base64

    import cv2

    from viewer.foxglove import COMPRESSED_IMAGE
    from viewer.foxglove import project as foxglove_project

    bag = tmp_path / "puzzle"
    res = _run(str(GOLDEN), "--ros2", "-o", str(bag))
    assert res.exit_code == 0, res.output
    topics = read_topics(bag)
    views = {t for t in topics if t.startswith("/puzzle/")}
    assert set(topics) - views == {"/tf_static", "/rosout", "/jisa/events"}
    assert {t.rsplit("/", 1)[1] for t in views} == {"assembly", "review", "solved"}
    assert any("asks for help" in m.msg for _, _, m in topics["/rosout"])
    fox = [m for m in foxglove_project(read_recording(GOLDEN).envelopes)
           if m.schema == COMPRESSED_IMAGE]
    ros = sorted(((t, topic, msg) for topic in views for _, t, msg in topics[topic]),
                 key=lambda r: (r[0], r[1]))
    assert len(ros) == len(fox) > 0
    for m in fox:
        match = [msg for t, topic, msg in ros if (t, topic) == (m.log_time_ns, m.topic)
                 and bytes(msg.data) == base64.b64decode(m.data["data"])]
        assert match and match[0].format == "jpeg"
        assert match[0].header.frame_id == m.data["frame_id"]
    img = cv2.imdecode(np.asarray(ros[0][2].data, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.ndim == 3
    with pytest.raises(RosbagError, match="no topic /scan"):
        read_rosbag(bag)  # no scans: `jisa slam run` refuses it in one line


def test_one_line_errors(tmp_path: Path) -> None:
    exists = tmp_path / "exists"
    exists.mkdir()
    cases = [
        ([str(GOLDEN), "-o", str(tmp_path / "b")], "--foxglove, --ros2 or --ros1"),
        ([str(GOLDEN), "--ros2", "--foxglove", "-o", str(tmp_path / "b")],
         "give one format, not --foxglove and --ros2"),
        ([str(GOLDEN), "--ros2"], "give -o DIR"),
        ([str(GOLDEN), "--ros2", "-o", str(exists)], "exists"),
        ([str(GOLDEN), "--ros2", "-o", str(tmp_path / "nowhere" / "b")], "no such directory"),
        ([str(tmp_path / "missing.mcap"), "--ros2", "-o", str(tmp_path / "b")],
         "no such file"),
    ]
    for args, needle in cases:
        res = _run(*args)
        assert res.exit_code == 2, (args, res.output)
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], \
            (args, res.output)
    assert not (tmp_path / "b").exists()
    assert list(exists.iterdir()) == []


def test_the_result_is_a_path_and_a_scan_never_estimated_leaves_no_transform() -> None:
    from viewer.ros2 import Messages, Ros2Projection, project, typestore

    store = typestore()
    fold = Ros2Projection(Messages(store.types))
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.5, 0.25], [2.0, 1.0, -3.0]])
    scan = SlamScan(4, np.array([1.0, 2.0, 8.0]), -0.5, 0.5, 8.0, (1.0, 2.0, 0.5))
    out = [*fold.project(Envelope("s", "world", 0, 10, scan)),
           *fold.project(Envelope("s", "robot", 0, 20, SlamPose(
               5, (1.0, 1.0, 0.0), (1.0, 1.0, 0.0), np.eye(3), 30.0, True))),
           *fold.project(Envelope("s", "robot", 1, 30, SlamTrajectory(
               np.arange(3, dtype=np.int64), poses)))]
    assert [m.topic for m in out] == [
        "/jisa/events", "/scan", "/odom", "/tf",
        "/jisa/events", "/slam/robot/pose",  # scan 5 was never seen: no map -> odom
        "/jisa/events", "/slam/robot/path"]
    (path,) = [m for m in out if m.topic == "/slam/robot/path"]
    back = store.deserialize_cdr(store.serialize_cdr(path.msg, path.msgtype), path.msgtype)
    assert back.header.frame_id == "map" and _ns(back.header.stamp) == 30
    got = [(p.pose.position.x, p.pose.position.y, _yaw(p.pose.orientation))
           for p in back.poses]
    assert np.allclose(got, poses, atol=1e-12)
    (laser,) = [m for m in out if m.topic == "/scan"]
    assert laser.msg.ranges.tolist() == [1.0, 2.0, math.inf]  # the miss at max_range
    assert fold.odom.waiting == {}  # scan 4, older than the estimate's, never will be
    # the bag opens with the laser's place, before any event
    (first,) = project([], store)
    assert (first.topic, first.stamp_ns) == ("/tf_static", 0)
    (tf,) = first.msg.transforms
    assert (tf.header.frame_id, tf.child_frame_id) == ("base_link", "laser")
    assert (tf.transform.translation.x, tf.transform.translation.y,
            _yaw(tf.transform.rotation)) == (0.0, 0.0, 0.0)


@pytest.mark.integration
def test_a_full_disk_is_one_line_and_leaves_no_bag(
        session: tuple[list[Envelope], Path, Path], small_disk: Path) -> None:
    _, mcap, _ = session
    out = small_disk / "bag"
    res = _run(str(mcap), "--ros2", "-o", str(out))
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0], res.output
    assert not out.exists()


def test_a_correction_moves_the_tf_tree_and_grids_are_snapshots() -> None:
    """A supervisor's correction estimates the last scan again: map -> odom follows it.
    Each grid message keeps the cells of its time while the fold goes on."""
    from viewer.ros2 import Messages, Ros2Projection, typestore

    fold = Ros2Projection(Messages(typestore().types), grid_every_ns=0)
    odom = (1.0, 2.0, 0.5)
    fold.project(Envelope("s", "world", 0, 10, SlamScan(
        4, np.array([1.0, 2.0]), 0.0, 0.5, 8.0, odom)))
    tfs = []
    for seq, (x, corrected) in enumerate([(1.0, False), (1.3, True)]):
        out = fold.project(Envelope("s", "robot", seq, 20 + seq, SlamPose(
            4, (x, 1.0, 0.2), (x, 1.0, 0.2), np.eye(3), 30.0, True, corrected)))
        tfs += [m.msg.transforms[0] for m in out if m.topic == "/tf"]
    assert len(tfs) == 2
    for tf, x in zip(tfs, (1.0, 1.3), strict=True):
        t_mo = (tf.transform.translation.x, tf.transform.translation.y,
                _yaw(tf.transform.rotation))
        got = _compose(t_mo, odom)
        assert got[:2] == pytest.approx((x, 1.0), abs=1e-12)
        assert math.remainder(got[2] - 0.2, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    grids = []
    for seq, (index, value) in enumerate([((0,), (100,)), ((1,), (0,))]):
        delta = SlamMapDelta("global", seq, seq == 0, 0.0, 0.0, 0.05, 1, 2,
                             np.array(index if seq else [], np.int64),
                             np.array([100, -1] if seq == 0 else value, np.int8))
        grids += [m.msg for m in fold.project(Envelope("s", "coordinator", seq, 30 + seq,
                                                       delta)) if m.topic == "/map"]
    assert [g.data.tolist() for g in grids] == [[100, -1], [100, 0]]


def test_the_recordings_metadata_is_the_bags_custom_data(tmp_path: Path) -> None:
    import json

    from ruamel.yaml import YAML

    bag = tmp_path / "puzzle"
    assert _run(str(GOLDEN), "--ros2", "-o", str(bag)).exit_code == 0
    info = YAML(typ="safe").load((bag / "metadata.yaml").read_text())
    info = info["rosbag2_bagfile_information"]
    assert info["version"] == 8  # QoS as a YAML string, the layout Humble's reader reads
    session = json.loads(info["custom_data"]["jisa.session"])
    assert session["session"] == "golden-puzzle"
    assert isinstance(info["topics_with_message_count"][0]["topic_metadata"][
        "offered_qos_profiles"], str)
