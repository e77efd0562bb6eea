"""The ROS bag player: the shared CARMEN log converted to a rosbag2 recording (and to a ROS 1
bag) gives the filter the same scans and the same run; bad bags are refused with one line,
before the run."""

from __future__ import annotations

import math
import sqlite3
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from typer.testing import CliRunner

from agents.robot.events import LaserScan
from agents.robot.motion_model import compose
from agents.sim.carmen import CarmenLog, read_carmen
from agents.sim.rosbag import (
    ZSTD_MAGIC,
    RosbagError,
    is_rosbag,
    quaternion_of_yaw,
    read_rosbag,
    yaw_of_quaternion,
)
from coordinator.cli.app import app
from coordinator.session import slam_experiment as experiment
from tests.slam.conftest import shared_freiburg

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types
runner = CliRunner()

#: Particles and scans of the comparison runs: the shared log has 292 scans in all.
PARTICLES = 10
SCANS = 300


# ------------------------------------------------------------------ writing bags
def _time(ns: int) -> Any:
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(ns: int, frame: str) -> Any:
    return T["std_msgs/msg/Header"](stamp=_time(ns), frame_id=frame)


def _pose_msg(pose: Sequence[float]) -> Any:
    qx, qy, qz, qw = quaternion_of_yaw(float(pose[2]))
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(pose[0]), y=float(pose[1]), z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))


def scan_msg(ns: int, ranges: np.ndarray, angle_min: float, increment: float,
             frame: str = "laser", range_max: float = 100.0) -> Any:
    n = len(ranges)
    return T["sensor_msgs/msg/LaserScan"](
        header=_header(ns, frame), angle_min=float(np.float32(angle_min)),
        angle_max=float(np.float32(angle_min + (n - 1) * increment)),
        angle_increment=float(np.float32(increment)), time_increment=0.0, scan_time=0.0,
        range_min=0.0, range_max=range_max, ranges=np.asarray(ranges, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32))


def odom_msg(ns: int, pose: Sequence[float], child: str = "base_link") -> Any:
    cov = np.zeros(36)
    v = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    return T["nav_msgs/msg/Odometry"](
        header=_header(ns, "odom"), child_frame_id=child,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose_msg(pose), covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=v, angular=v), covariance=cov))


def pose_stamped_msg(ns: int, pose: Sequence[float]) -> Any:
    return T["geometry_msgs/msg/PoseStamped"](header=_header(ns, "map"), pose=_pose_msg(pose))


def tf_static_msg(links: Iterable[tuple[str, str, Sequence[float]]]) -> Any:
    """(parent, child, (x, y, z, yaw)) transforms."""
    out = []
    for parent, child, (x, y, z, yaw) in links:
        qx, qy, qz, qw = quaternion_of_yaw(yaw)
        out.append(T["geometry_msgs/msg/TransformStamped"](
            header=_header(0, parent), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                rotation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))))
    return T["tf2_msgs/msg/TFMessage"](transforms=out)


def tf_msg(ns: int, links: Iterable[tuple[str, str, Sequence[float]]]) -> Any:
    """Transforms (parent, child, (x, y, yaw)) stamped ``ns``, as on /tf."""
    out = []
    for parent, child, (x, y, yaw) in links:
        qx, qy, qz, qw = quaternion_of_yaw(float(yaw))
        out.append(T["geometry_msgs/msg/TransformStamped"](
            header=_header(ns, parent), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=0.0),
                rotation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))))
    return T["tf2_msgs/msg/TFMessage"](transforms=out)


@dataclass
class Topic:
    name: str
    msgtype: str
    messages: list[tuple[int, Any]]  # (receive time ns, message)


def write_bag(path: Path, topics: Sequence[Topic],
              storage: StoragePlugin = StoragePlugin.MCAP,
              compression: CompressionMode | None = None) -> Path:
    """A rosbag2 directory at `path`, the messages in receive-time order (`compression`:
    rosbag2's zstd compression of each message or of the whole file)."""
    writer = Writer(path, version=9, storage_plugin=storage)
    if compression is not None:
        writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        conns = {t.name: writer.add_connection(t.name, t.msgtype, typestore=TS) for t in topics}
        items = sorted(((ns, k, t.name, m) for t in topics for k, (ns, m) in
                        enumerate(t.messages)), key=lambda i: (i[0], i[1]))
        for ns, _, name, msg in items:
            writer.write(conns[name], ns, TS.serialize_cdr(msg, dict(
                (t.name, t.msgtype) for t in topics)[name]))
    return path


def _ros1_store() -> Any:
    """ROS 1 Noetic's types, and the two transform messages its store leaves out: tf2's
    and the older tf package's, of the same layout."""
    store = get_typestore(Stores.ROS1_NOETIC)
    for name in ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"):
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", name))
    return store


TS1 = _ros1_store()


def as_ros1(msg: Any, msgtype: str | None = None) -> Any:
    """A ROS 2 message built by the helpers above as the ROS 1 message of the same fields
    (`msgtype` renames it; a ROS 1 header adds `seq`)."""
    cls = TS1.types[msgtype or msg.__msgtype__]
    values: dict[str, Any] = {}
    for name in cls.__dataclass_fields__:
        if name == "seq":
            values[name] = 0
            continue
        v = getattr(msg, name)
        values[name] = (as_ros1(v) if hasattr(v, "__msgtype__") else
                        [as_ros1(x) for x in v] if isinstance(v, list) else v)
    return cls(**values)


def write_bag1(path: Path, topics: Sequence[Topic]) -> Path:
    """A ROS 1 bag file at `path` of the same topics (their messages converted by
    `as_ros1`), in receive-time order."""
    with Writer1(path) as writer:
        conns = {t.name: writer.add_connection(t.name, t.msgtype, typestore=TS1)
                 for t in topics}
        items = sorted(((ns, k, t.name, t.msgtype, m) for t in topics for k, (ns, m) in
                        enumerate(t.messages)), key=lambda i: (i[0], i[1]))
        for ns, _, name, msgtype, msg in items:
            writer.write(conns[name], ns, TS1.serialize_ros1(as_ros1(msg, msgtype), msgtype))
    return path


def bag_of_log(log: CarmenLog, path: Path, storage: StoragePlugin = StoragePlugin.MCAP,
               tf_static: bool = True, ros1: bool = False,
               compression: CompressionMode | None = None) -> Path:
    """The CARMEN player's events as a rosbag2 recording (`ros1`: a ROS 1 bag file): each
    scan on /scan, its odometry (the synthesised odometry `jisa slam run` gives a
    corrected log) on /odom at the scan's stamp, the log's poses on /truth, a zero base
    -> laser offset on /tf_static."""
    assert log.ground_truth is not None
    scans, odom, truth = [], [], []
    for s, gt in zip(log.scans, log.ground_truth, strict=True):
        scans.append((s.stamp_ns, scan_msg(s.stamp_ns, s.ranges, float(s.angles[0]),
                                           float(s.angles[1] - s.angles[0]))))
        odom.append((s.stamp_ns, odom_msg(s.stamp_ns, s.odom)))
        truth.append((s.stamp_ns, pose_stamped_msg(s.stamp_ns, gt)))
    topics = [Topic("/scan", "sensor_msgs/msg/LaserScan", scans),
              Topic("/odom", "nav_msgs/msg/Odometry", odom),
              Topic("/truth", "geometry_msgs/msg/PoseStamped", truth)]
    if tf_static:
        topics.append(Topic("/tf_static", "tf2_msgs/msg/TFMessage",
                            [(0, tf_static_msg([("base_link", "laser", (0, 0, 0, 0))]))]))
    return write_bag1(path, topics) if ros1 else write_bag(path, topics, storage, compression)


def as_ros_messages_hold_it(log: CarmenLog) -> CarmenLog:
    """The log as a LaserScan and an Odometry message can carry it: ranges and the beam
    geometry (angle_min, angle_increment) in float32, headings through a quaternion."""
    def heading(p: np.ndarray) -> np.ndarray:
        return np.array([p[0], p[1], yaw_of_quaternion(*quaternion_of_yaw(float(p[2])))])

    scans = []
    for s in log.scans:
        a0, inc = np.float32(s.angles[0]), np.float32(s.angles[1] - s.angles[0])
        angles = float(a0) + np.arange(len(s.angles), dtype=np.float64) * float(inc)
        scans.append(LaserScan(s.stamp_ns, s.ranges.astype(np.float32).astype(np.float64),
                               angles, heading(s.odom)))
    assert log.ground_truth is not None
    truth = np.array([heading(p) for p in log.ground_truth])
    return CarmenLog(scans, [], truth, log.corrected, log.beams)


# ------------------------------------------------------------------ the shared log
@pytest.fixture(scope="module")
def freiburg(tmp_path_factory: pytest.TempPathFactory) -> tuple[CarmenLog, Path]:
    # the odometry `jisa slam run LOG` synthesises
    log = read_carmen(shared_freiburg(), noise_seed=0)
    log = CarmenLog(log.scans[:SCANS], [], None if log.ground_truth is None else
                    log.ground_truth[:SCANS], log.corrected, log.beams)
    return log, bag_of_log(log, tmp_path_factory.mktemp("bag") / "freiburg")


def test_the_conversion_keeps_what_the_filter_sees(freiburg: tuple[CarmenLog, Path]) -> None:
    log, bag_dir = freiburg
    mcap = next(bag_dir.glob("*.mcap"))
    for path in (bag_dir, mcap):
        assert is_rosbag(path)
        bag = read_rosbag(path, truth_topic="/truth")
        assert bag.offset_source == "/tf_static" and not np.any(bag.laser_offset)
        assert bag.notes == []
        got, ros = bag.log, as_ros_messages_hold_it(log)
        assert len(got.scans) == len(log.scans) and got.beams == log.beams == 360
        assert got.odometry == [] and got.ground_truth is not None
        # scans of one beam geometry share one read-only array of angles
        assert len({id(s.angles) for s in got.scans}) == 1
        assert not got.scans[0].angles.flags.writeable
        for a, b, c in zip(got.scans, ros.scans, log.scans, strict=True):
            # Exactly what the messages can hold ...
            assert a.stamp_ns == b.stamp_ns == c.stamp_ns
            assert np.array_equal(a.ranges, b.ranges, equal_nan=True)
            assert np.array_equal(a.angles, b.angles)
            assert np.array_equal(a.odom, b.odom)
            # ... which is the CARMEN log's to float32's and a quaternion's precision.
            assert np.array_equal(np.isinf(a.ranges), np.isinf(c.ranges))
            fin = np.isfinite(c.ranges)
            assert np.allclose(a.ranges[fin], c.ranges[fin], rtol=2**-24, atol=0)
            assert np.max(np.abs(a.angles - c.angles)) < 1e-7
            assert np.array_equal(a.odom[:2], c.odom[:2])
            assert abs(math.remainder(a.odom[2] - c.odom[2], 2 * math.pi)) < 1e-12
        assert np.array_equal(got.ground_truth, ros.ground_truth)


def test_the_bag_and_the_log_give_the_same_run(freiburg: tuple[CarmenLog, Path]) -> None:
    """Same seeds, same trajectory (equal poses), same ATE, bit for bit, against the log
    as the messages carry it (`as_ros_messages_hold_it`).

    Against the log's own float64 values the run is not bit-equal: float32 ranges move a
    beam's end by up to 6e-8 of its range (5 um at 80 m) and the beam angles by 4e-8 rad,
    and the filter's scan matching amplifies such differences (a climb's step taken or
    not, another particle resampled). The ATE stays within 0.3 mm of the log's (seeds
    0, 1, 3 measured); the test allows 5 mm."""
    log, bag_dir = freiburg
    bag = experiment.read_bag(bag_dir, truth_topic="/truth")
    from_bag = experiment.run_rosbag(bag, bag_dir.name, PARTICLES, seed=3)
    from_log = experiment.run_carmen(as_ros_messages_hold_it(log), "freiburg", PARTICLES,
                                     seed=3)
    assert np.array_equal(from_bag.estimate, from_log.estimate)
    assert from_bag.figures["digest"] == from_log.figures["digest"]
    assert np.array_equal(from_bag.occupancy, from_log.occupancy)
    assert from_bag.geometry == from_log.geometry
    for key in ("ate_rmse_m", "rpe10_trans_m", "rpe10_rot_deg", "online_ate_rmse_m",
                "odom_ate_rmse_m", "scans", "updates", "success"):
        assert from_bag.figures[key] == from_log.figures[key], key
    assert from_bag.figures["scans"] == len(log.scans)
    assert from_bag.figures["ate_rmse_m"] < 0.1
    assert from_bag.figures["format"] == "rosbag2"
    assert from_bag.figures["laser_offset_source"] == "/tf_static"
    as_logged = experiment.run_carmen(log, "freiburg", PARTICLES, seed=3)
    assert abs(as_logged.figures["ate_rmse_m"] - from_bag.figures["ate_rmse_m"]) < 0.005


def test_a_ros1_bag_gives_the_run_of_the_ros2_bag(freiburg: tuple[CarmenLog, Path],
                                                  tmp_path: Path) -> None:
    """The same log as a ROS 1 bag file: the same scans, odometry and truth as the ROS 2
    bag's, and the same run to the bit."""
    log, bag_dir = freiburg
    bag1 = bag_of_log(log, tmp_path / "freiburg.bag", ros1=True)
    assert is_rosbag(bag1)
    one, two = read_rosbag(bag1, truth_topic="/truth"), read_rosbag(bag_dir, truth_topic="/truth")
    assert (one.format, two.format) == ("rosbag1", "rosbag2")
    assert one.offset_source == "/tf_static" and one.notes == []
    for a, b in zip(one.log.scans, two.log.scans, strict=True):
        assert a.stamp_ns == b.stamp_ns
        assert np.array_equal(a.ranges, b.ranges, equal_nan=True)
        assert np.array_equal(a.angles, b.angles) and np.array_equal(a.odom, b.odom)
    assert np.array_equal(one.log.ground_truth, two.log.ground_truth)  # type: ignore[arg-type]
    from_one = experiment.run_rosbag(one, bag1.name, PARTICLES, seed=3)
    from_two = experiment.run_rosbag(two, bag_dir.name, PARTICLES, seed=3)
    assert from_one.figures["digest"] == from_two.figures["digest"]
    assert from_one.figures["ate_rmse_m"] == from_two.figures["ate_rmse_m"] < 0.1
    assert from_one.figures["format"] == "rosbag1"


@pytest.mark.parametrize(("mode", "storage"), [
    (CompressionMode.FILE, StoragePlugin.MCAP), (CompressionMode.FILE, StoragePlugin.SQLITE3),
    (CompressionMode.MESSAGE, StoragePlugin.MCAP),
    (CompressionMode.MESSAGE, StoragePlugin.SQLITE3)])
def test_a_compressed_bag_reads_as_the_plain_one(freiburg: tuple[CarmenLog, Path],
                                                 tmp_path: Path, mode: CompressionMode,
                                                 storage: StoragePlugin) -> None:
    """rosbag2's zstd compression (`ros2 bag record --compression-mode file|message`):
    the bag's directory, and its storage file on its own (without the metadata.yaml
    that says it is compressed), give the scans, odometry and truth of the plain bag."""
    log, plain = freiburg
    bag = bag_of_log(log, tmp_path / "bag", storage, compression=mode)
    (only,) = [f for f in bag.iterdir() if f.name != "metadata.yaml"]
    suffix = {StoragePlugin.MCAP: ".mcap", StoragePlugin.SQLITE3: ".db3"}[storage]
    assert only.name.endswith(suffix + (".zstd" if mode == CompressionMode.FILE else ""))
    alone = tmp_path / only.name
    only.rename(alone)  # no metadata.yaml beside it
    if mode == CompressionMode.MESSAGE:  # the lone file's messages are zstd frames
        from rosbags.highlevel import AnyReader

        with AnyReader([alone]) as reader:
            raws = [bytes(raw[:4]) for _, _, raw in reader.messages()]
        assert raws and set(raws) == {ZSTD_MAGIC}
    want = read_rosbag(plain, truth_topic="/truth")
    for path in (alone, bag_of_log(log, tmp_path / "dir", storage, compression=mode)):
        assert is_rosbag(path)
        got = read_rosbag(path, truth_topic="/truth")
        assert (got.format, got.offset_source, got.notes) == ("rosbag2", "/tf_static", [])
        assert len(got.log.scans) == len(want.log.scans)
        for a, b in zip(got.log.scans, want.log.scans, strict=True):
            assert a.stamp_ns == b.stamp_ns and np.array_equal(a.odom, b.odom)
            assert np.array_equal(a.ranges, b.ranges, equal_nan=True)
        assert np.array_equal(got.log.ground_truth, want.log.ground_truth)  # type: ignore


def test_an_old_ros1_bag_has_its_odometry_on_tf_as_tf_messages(tmp_path: Path) -> None:
    """ROS 1 bags from before tf2 carry `tf/tfMessage` on /tf: read as tf2's."""
    s = 1_000_000_000
    scans = [(k * s // 2 + s, scan_msg(k * s // 2 + s, _ranges(3.0 + 0.1 * k), ANGLE_MIN,
                                       INC, frame="/base_laser")) for k in range(4)]
    tf = [(k * s // 4 + s, tf_msg(k * s // 4 + s, [("/odom", "/base_link",
                                                    (0.05 * k, 0.0, 0.01 * k))]))
          for k in range(7)]
    bag = write_bag1(tmp_path / "old.bag", [
        Topic("/scan", "sensor_msgs/msg/LaserScan", scans),
        Topic("/tf", "tf/msg/tfMessage", tf)])
    got = read_rosbag(bag)
    assert got.format == "rosbag1" and got.odom_topic == "/tf"
    assert got.notes[0].startswith("no /odom: the odometry is the odom -> base transform")
    assert got.base_frame == "base_link" and got.laser_frame == "base_laser"
    odom = np.array([sc.odom for sc in got.log.scans])
    np.testing.assert_allclose(odom, [[0.1 * k, 0.0, 0.02 * k] for k in range(4)], atol=1e-12)


# ------------------------------------------------------------------ small bags
ANGLE_MIN, INC, BEAMS = -math.pi / 2, math.pi / 180, 181


def _ranges(value: float = 3.0, n: int = BEAMS) -> np.ndarray:
    return np.full(n, value)


def small_bag(path: Path, *, scans: Sequence[tuple[int, np.ndarray]] | None = None,
              odom: Sequence[tuple[int, Sequence[float]]] | None = None,
              odom_type: str = "nav_msgs/msg/Odometry", extra: Sequence[Topic] = (),
              storage: StoragePlugin = StoragePlugin.MCAP, frame: str = "laser") -> Path:
    s = 1_000_000_000
    scans = scans if scans is not None else [(k * s // 2 + s, _ranges(3.0 + 0.1 * k))
                                             for k in range(6)]
    odom = odom if odom is not None else [(k * s // 4 + s, (0.05 * k, 0.0, 0.01 * k))
                                          for k in range(13)]
    make = odom_msg if odom_type == "nav_msgs/msg/Odometry" else pose_stamped_msg
    topics = [Topic("/scan", "sensor_msgs/msg/LaserScan", _received(
                    [(ns, scan_msg(ns, r, ANGLE_MIN, INC, frame)) for ns, r in scans])),
              Topic("/odom", odom_type, _received([(ns, make(ns, p)) for ns, p in odom])),
              *extra]
    return write_bag(path, topics, storage)


def _received(messages: list[tuple[int, Any]]) -> list[tuple[int, Any]]:
    """Receive times in the order given (a header stamp may go backwards, the bag's time
    does not)."""
    out, last = [], -1
    for ns, msg in messages:
        last = max(ns, last + 1)
        out.append((last, msg))
    return out


def test_odometry_is_interpolated_to_each_scan_and_scans_outside_are_dropped(
        tmp_path: Path) -> None:
    s = 1_000_000_000
    bag = small_bag(tmp_path / "b", scans=[(s // 2, _ranges()), (s + s // 4, _ranges()),
                                           (2 * s, _ranges()), (4 * s, _ranges())],
                    odom=[(s, (0.0, 0.0, 3.0)), (2 * s, (1.0, 2.0, -3.0))])
    out = read_rosbag(bag)
    poses = np.array([e.odom for e in out.log.scans])
    assert [e.stamp_ns for e in out.log.scans] == [s + s // 4, 2 * s]
    # a quarter of the way, theta along the shorter arc (through pi)
    step = math.remainder(-3.0 - 3.0, 2 * math.pi)
    assert np.allclose(poses[0], [0.25, 0.5, math.remainder(3.0 + 0.25 * step, 2 * math.pi)])
    assert np.allclose(poses[1], [1.0, 2.0, -3.0])
    assert any("2 scan(s) outside the time span of /odom dropped" in n for n in out.notes)
    # no /tf_static: the laser sits on the base, and the user is told
    assert out.offset_source == "none" and not np.any(out.laser_offset)
    assert any("offset is taken as zero" in n for n in out.notes)
    scan = out.log.scans[0]
    assert np.allclose(scan.angles[[0, -1]], [-math.pi / 2, math.pi / 2], atol=1e-6)
    assert out.log.beams == BEAMS and out.log.ground_truth is None


def test_the_laser_offset_comes_from_tf_static(tmp_path: Path) -> None:
    tf = Topic("/tf_static", "tf2_msgs/msg/TFMessage", [(0, tf_static_msg([
        ("base_link", "mount", (0.1, 0.05, 0.3, 0.2)),
        ("mount", "laser", (0.2, 0.0, 0.1, -0.1)),
        ("base_link", "camera", (0.0, 0.0, 0.5, 0.0))]))])
    truth = Topic("/gt", "nav_msgs/msg/Odometry",
                  [(ns, odom_msg(ns, (0.5, 0.0, 0.0))) for ns in (0, 10_000_000_000)])
    bag = small_bag(tmp_path / "b", extra=[tf, truth])
    plain = read_rosbag(small_bag(tmp_path / "plain", extra=[truth]), truth_topic="/gt")
    out = read_rosbag(bag, truth_topic="/gt")
    expected = compose(np.array([0.1, 0.05, 0.2]), np.array([0.2, 0.0, -0.1]))
    assert out.offset_source == "/tf_static" and out.notes == []
    assert np.allclose(out.laser_offset, expected)
    # the filter tracks the laser: the base's odometry and truth moved by the offset
    base = np.array([s.odom for s in plain.log.scans])
    assert np.allclose([s.odom for s in out.log.scans], compose(base, expected))
    assert out.log.ground_truth is not None
    assert np.allclose(out.log.ground_truth, compose(np.array([0.5, 0.0, 0.0]), expected))
    # the scans are the base's own frame: no offset, no note
    same = read_rosbag(small_bag(tmp_path / "same", frame="base_link"))
    assert same.offset_source == "same frame" and same.notes == []


def test_odometry_on_tf_is_the_odom_to_base_transform(tmp_path: Path) -> None:
    """A bag without /odom takes the odometry from /tf (odom -> the base the laser hangs
    from), the same poses as the Odometry messages would give; `--odom-topic /tf` too."""
    s = 1_000_000_000
    odom = [(k * s // 4 + s, (0.05 * k, 0.02 * k, 0.01 * k)) for k in range(13)]
    static = Topic("/tf_static", "tf2_msgs/msg/TFMessage", [(0, tf_static_msg([
        ("base_footprint", "base_link", (0.0, 0.0, 0.1, 0.0)),
        ("base_link", "laser", (0.2, 0.05, 0.2, 0.1))]))])
    with_odom = read_rosbag(write_bag(tmp_path / "odom", [
        Topic("/scan", "sensor_msgs/msg/LaserScan",
              [(k * s // 2 + s, scan_msg(k * s // 2 + s, _ranges(), ANGLE_MIN, INC))
               for k in range(6)]),
        Topic("/odom", "nav_msgs/msg/Odometry",
              [(ns, odom_msg(ns, p, child="base_footprint")) for ns, p in odom]), static]))
    # /tf also carries a map -> odom correction and a second robot's odometry: neither is
    # this robot's (the laser hangs from base_footprint)
    tf = Topic("/tf", "tf2_msgs/msg/TFMessage", [
        (ns, tf_msg(ns, [("map", "odom", (1.0, 2.0, 0.3)), ("odom", "base_footprint", p),
                         ("odom", "other_robot", (5.0, 5.0, 0.0))])) for ns, p in odom])
    scans = Topic("/scan", "sensor_msgs/msg/LaserScan",
                  [(k * s // 2 + s, scan_msg(k * s // 2 + s, _ranges(), ANGLE_MIN, INC))
                   for k in range(6)])
    bag = write_bag(tmp_path / "tf", [scans, tf, static])
    for out in (read_rosbag(bag), read_rosbag(bag, odom_topic="/tf")):
        assert out.base_frame == "base_footprint" and out.offset_source == "/tf_static"
        assert np.allclose(out.laser_offset, with_odom.laser_offset)
        assert len(out.log.scans) == len(with_odom.log.scans) == 6
        for a, b in zip(out.log.scans, with_odom.log.scans, strict=True):
            assert a.stamp_ns == b.stamp_ns and np.allclose(a.odom, b.odom, atol=1e-12)
    assert any("the odometry is the odom -> base transform on /tf" in n
               for n in read_rosbag(bag).notes)
    assert not any("/tf" in n for n in read_rosbag(bag, odom_topic="/tf").notes)
    # with the laser hanging from neither of odom's children, the base is not known
    lost = write_bag(tmp_path / "lost", [scans, tf])
    with pytest.raises(RosbagError, match="hangs from none of them"):
        read_rosbag(lost)
    # one child of odom, but /tf_static hangs the laser from another frame: refused too
    alone = Topic("/tf", "tf2_msgs/msg/TFMessage",
                  [(ns, tf_msg(ns, [("odom", "other_robot", p)])) for ns, p in odom])
    with pytest.raises(RosbagError, match="to other_robot, and the laser frame 'laser' "
                                          "hangs from none of them"):
        read_rosbag(write_bag(tmp_path / "alone", [scans, alone, static]))
    # a frame that is not the base may be out of order: only the base's series counts
    messy = Topic("/tf", "tf2_msgs/msg/TFMessage", [
        (ns, tf_msg(ns, [("/odom", "/base_footprint", p)])) for ns, p in odom] + [
        (odom[-1][0] + k + 1, tf_msg(t, [("odom", "other_robot", (0, 0, 0))]))
        for k, t in enumerate((5 * s, s))])  # other_robot's second stamp is earlier
    out = read_rosbag(write_bag(tmp_path / "messy", [scans, messy, static]))
    assert out.base_frame == "base_footprint"
    # /odom named on purpose is not replaced by /tf
    with pytest.raises(RosbagError, match="no topic /odom"):
        read_rosbag(bag, odom_topic="/odom")


def test_a_tilted_laser_is_refused(tmp_path: Path) -> None:
    q = T["geometry_msgs/msg/Quaternion"](x=math.sin(0.25), y=0.0, z=0.0, w=math.cos(0.25))
    tr = T["geometry_msgs/msg/TransformStamped"](
        header=_header(0, "base_link"), child_frame_id="laser",
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.2), rotation=q))
    tf = Topic("/tf_static", "tf2_msgs/msg/TFMessage",
               [(0, T["tf2_msgs/msg/TFMessage"](transforms=[tr]))])
    with pytest.raises(RosbagError, match=r"tilted 28\.6 deg"):
        read_rosbag(small_bag(tmp_path / "b", extra=[tf]))


def _static(rotation: tuple[float, float, float, float], xyz: Sequence[float] = (0.2, 0.1, 0.3)
            ) -> Topic:
    """/tf_static with base_link -> laser at `xyz` and the quaternion `rotation`."""
    x, y, z, w = rotation
    tr = T["geometry_msgs/msg/TransformStamped"](
        header=_header(0, "base_link"), child_frame_id="laser",
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)))
    return Topic("/tf_static", "tf2_msgs/msg/TFMessage",
                 [(0, T["tf2_msgs/msg/TFMessage"](transforms=[tr]))])


@pytest.mark.parametrize(("turn", "a0"), [("roll", -1.5), ("pitch", -1.5), ("roll", -1.0)])
def test_an_upside_down_laser_is_read_mirrored(tmp_path: Path, turn: str, a0: float) -> None:
    """A laser rolled (or pitched) 180 degrees scans the level plane mirrored: read as
    the level laser that sees the same, the ranges reversed and the angles negated, at
    the yaw its x axis has in the base's plane; the user is told."""
    s = 1_000_000_000
    inc, n = 2.0 ** -7, 385  # exact in float32: the last beam at a0 + 3
    rng = np.random.default_rng(3)
    seen = [(k * s // 2 + s, rng.uniform(1.0, 6.0, n)) for k in range(6)]

    def bag(name: str, ranges: list[tuple[int, np.ndarray]], static: Topic,
            first: float = a0) -> Path:
        return write_bag(tmp_path / name, [
            Topic("/scan", "sensor_msgs/msg/LaserScan",
                  [(ns, scan_msg(ns, r, first, inc)) for ns, r in ranges]),
            Topic("/odom", "nav_msgs/msg/Odometry",
                  [(k * s // 4 + s, odom_msg(k * s // 4 + s, (0.05 * k, 0.0, 0.01 * k)))
                   for k in range(13)]), static])

    yaw = 0.3
    # upside down: the laser's x axis at `yaw` in the base's plane, its z axis down
    c, sn = math.cos(yaw / 2), math.sin(yaw / 2)
    flipped = (c, sn, 0.0, 0.0) if turn == "roll" else (-sn, c, 0.0, 0.0)
    # pitched by pi the x axis points backwards: that is the yaw the base sees
    level_yaw = yaw if turn == "roll" else math.remainder(yaw + math.pi, 2 * math.pi)
    upside = read_rosbag(bag("upside", seen, _static(flipped)))
    # the level laser that sees the same: its first beam where the upside-down one's last
    # points, mirrored
    level = read_rosbag(bag("level", [(ns, r[::-1]) for ns, r in seen],
                            _static(quaternion_of_yaw(level_yaw)), -(a0 + (n - 1) * inc)))
    assert upside.mirrored and not level.mirrored
    assert any("upside down" in note for note in upside.notes)
    assert np.allclose(upside.laser_offset, level.laser_offset, atol=1e-9)
    for u, v in zip(upside.log.scans, level.log.scans, strict=True):
        assert np.array_equal(u.ranges, v.ranges) and np.array_equal(u.angles, v.angles)
        assert np.allclose(u.odom, v.odom, atol=1e-9)
    assert np.all(np.diff(upside.log.scans[0].angles) > 0)
    # 10 degrees off upside down is as tilted as 10 degrees off level
    off = (math.sin(math.radians(85)), 0.0, 0.0, math.cos(math.radians(85)))
    with pytest.raises(RosbagError, match=r"is 10\.0 deg off upside down against"):
        read_rosbag(bag("off", seen, _static(off)))


def test_db3_and_mcap_files_are_read_on_their_own(tmp_path: Path) -> None:
    for storage, suffix in ((StoragePlugin.SQLITE3, ".db3"), (StoragePlugin.MCAP, ".mcap")):
        d = small_bag(tmp_path / suffix[1:], storage=storage)
        (f,) = d.glob(f"*{suffix}")
        a, b = read_rosbag(d), read_rosbag(f)
        assert len(a.log.scans) == len(b.log.scans) == 6
        assert all(np.array_equal(x.odom, y.odom) for x, y in zip(a.log.scans, b.log.scans,
                                                                     strict=True))


def test_a_bag_runs_from_the_command_line_and_writes_a_nav2_map(tmp_path: Path) -> None:
    truth = Topic("/gt", "geometry_msgs/msg/PoseStamped",
                  [(ns, pose_stamped_msg(ns, (0.05 * k, 0.0, 0.01 * k)))
                   for k, ns in enumerate(range(1_000_000_000, 4_250_000_000, 250_000_000))])
    bag = small_bag(tmp_path / "b", extra=[truth])
    out, maps = tmp_path / "f.json", tmp_path / "maps"
    res = runner.invoke(app, ["slam", "run", str(bag), "--particles", "3", "--truth-topic",
                              "/gt", "--json", str(out), "--map-out", str(maps)])
    assert res.exit_code == 0, res.output
    import json

    from agents.grid.nav2 import read_map

    figures = json.loads(out.read_text())
    assert figures["scans"] == 6 and figures["format"] == "rosbag2"
    assert figures["truth_topic"] == "/gt" and "ate_rmse_m" in figures
    assert "offset is taken as zero" in res.stderr
    grid, geometry = read_map(maps / "map.yaml")
    assert (maps / "map.pgm").is_file() and (grid == 100).any() and (grid == 0).any()
    assert geometry.delta == 0.05


# ------------------------------------------------------------------ bad bags
def _garbage(path: Path) -> Path:
    path.write_bytes(b"\x89MCAP0\r\nnot really")
    return path


def _broken_sqlite(path: Path) -> Path:
    sqlite3.connect(path).close()
    return path


S = 1_000_000_000
BAD_BAGS: list[tuple[str, Any, str]] = [
    ("missing odometry", lambda p: write_bag(p, [Topic("/scan", "sensor_msgs/msg/LaserScan", [
        (S, scan_msg(S, _ranges(), ANGLE_MIN, INC))])]),
     "b: no topic /odom (--odom-topic); the bag has /scan (sensor_msgs/msg/LaserScan)"),
    ("odometry of the wrong type", lambda p: small_bag(p, odom_type=
                                                       "geometry_msgs/msg/PoseStamped"),
     "b: topic /odom is geometry_msgs/msg/PoseStamped, not nav_msgs/msg/Odometry or "
     "tf2_msgs/msg/TFMessage or tf/msg/tfMessage (--odom-topic)"),
    ("odometry on /tf from no odom frame", lambda p: write_bag(p, [
        Topic("/scan", "sensor_msgs/msg/LaserScan", [(S, scan_msg(S, _ranges(), ANGLE_MIN,
                                                                  INC))]),
        Topic("/tf", "tf2_msgs/msg/TFMessage", [(S, tf_msg(S, [("map", "base_link",
                                                                (0, 0, 0))]))])]),
     "b: no transform from the frame 'odom' on /tf: no odometry (--odom-topic)"),
    ("an empty scan", lambda p: small_bag(p, scans=[(S, _ranges()), (2 * S, _ranges(n=0))]),
     "b: scan 1 (stamp 2000000000 ns) has no ranges"),
    ("no finite range", lambda p: small_bag(p, scans=[(S, _ranges(math.nan)),
                                                      (2 * S, _ranges(math.inf))]),
     "b: no scan on /scan holds a single finite range: nothing to map"),
    ("scans going backwards", lambda p: small_bag(p, scans=[(2 * S, _ranges()),
                                                            (S, _ranges())]),
     "b: time goes backwards on /scan: scan 1 is stamped 1000000000 ns, after a scan "
     "stamped 2000000000 ns"),
    ("odometry going backwards", lambda p: small_bag(p, odom=[(S, (0, 0, 0)),
                                                              (3 * S, (1, 0, 0)),
                                                              (2 * S, (2, 0, 0))]),
     "b: time goes backwards on /odom: message 2 is stamped 2000000000 ns, after one stamped "
     "3000000000 ns"),
    ("no scan within the odometry", lambda p: small_bag(p, odom=[(10 * S, (0, 0, 0)),
                                                                 (11 * S, (1, 0, 0))]),
     "b: no scan on /scan lies within the time span of /odom"),
    ("not a bag at all", lambda p: _garbage(p.with_suffix(".mcap")),
     "b.mcap: cannot read the recording"),
    ("an empty database", lambda p: _broken_sqlite(p.with_suffix(".db3")),
     "b.db3: cannot read the recording"),
    ("a compressed file that is not zstd", lambda p: _garbage(p.with_suffix(".mcap.zstd")),
     "b.mcap.zstd: cannot read the recording"),
    ("a ROS 1 bag that is not one", lambda p: _garbage(p.with_suffix(".bag")),
     "b.bag: cannot read the recording"),
    ("a ROS 1 bag without odometry", lambda p: write_bag1(p.with_suffix(".bag"), [
        Topic("/scan", "sensor_msgs/msg/LaserScan", [(S, scan_msg(S, _ranges(), ANGLE_MIN,
                                                                  INC))])]),
     "b.bag: no topic /odom (--odom-topic); the bag has /scan (sensor_msgs/msg/LaserScan)"),
]


@pytest.mark.parametrize(("make", "message"), [(m, msg) for _, m, msg in BAD_BAGS],
                         ids=[name for name, _, _ in BAD_BAGS])
def test_a_bad_bag_is_one_line_and_exit_2_before_the_run(tmp_path: Path, make: Any,
                                                         message: str) -> None:
    path = make(tmp_path / "b")
    res = runner.invoke(app, ["slam", "run", str(path), "--particles", "2"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert res.stdout == ""  # no figures: the filter never ran


@pytest.mark.parametrize(("args", "message"), [
    (["--truth-topic", "/odom_wrong"], "no topic /odom_wrong (--truth-topic); the bag has "
                                       "/odom (nav_msgs/msg/Odometry), /scan"),
    (["--truth-topic", "/scan"], "topic /scan is sensor_msgs/msg/LaserScan, not "
                                 "nav_msgs/msg/Odometry or geometry_msgs/msg/PoseStamped"),
    (["--scan-topic", "/laser"], "no topic /laser (--scan-topic)"),
    (["--log-kind", "raw"], "--log-kind applies to a CARMEN log"),
    (["--scan-topic", " "], "--scan-topic must name a topic"),
])
def test_bad_topic_options_are_refused(tmp_path: Path, args: list[str], message: str) -> None:
    bag = small_bag(tmp_path / "b")
    res = runner.invoke(app, ["slam", "run", str(bag), *args])
    assert res.exit_code == 2 and message in res.stderr, res.output
    assert len(res.stderr.strip().splitlines()) == 1


def test_topic_options_need_a_bag(tmp_path: Path) -> None:
    res = runner.invoke(app, ["slam", "run", "--scenario", "arena", "--scan-topic", "/s"])
    assert res.exit_code == 2 and "--scan-topic: for a ROS bag" in res.stderr
    log = tmp_path / "x.log"
    log.write_text("x\n")
    res = runner.invoke(app, ["slam", "run", str(log), "--truth-topic", "/t"])
    assert res.exit_code == 2 and "not for a CARMEN log" in res.stderr
    d = tmp_path / "d"
    d.mkdir()
    res = runner.invoke(app, ["slam", "run", str(d)])
    assert res.exit_code == 2 and "a rosbag2 directory with metadata.yaml" in res.stderr
