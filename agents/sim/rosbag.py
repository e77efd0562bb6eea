"""ROS bag player: ``sensor_msgs/msg/LaserScan`` and ``nav_msgs/msg/Odometry`` (or the
odometry's transforms on ``/tf``, ``tf2_msgs/msg/TFMessage``) in, the CARMEN player's
events out (``agents.sim.carmen.CarmenLog``), so that the filter and the
metrics run on a ROS recording unchanged.

A recording is a rosbag2 directory (with ``metadata.yaml``), a single ``.mcap`` or
``.db3`` storage file, or a ROS 1 ``.bag`` file (whose message definitions it carries;
an old ROS 1 bag's ``tf/tfMessage`` reads as ``tf2_msgs/msg/TFMessage``); the messages
are read with the ``rosbags`` library, ROS 1 and ROS 2 alike. rosbag2's zstd
compression needs no ``metadata.yaml`` either: a file compressed whole
(``--compression-mode file``: ``.mcap.zstd``, ``.db3.zstd``) is decompressed to a
temporary file first, and a single storage file whose messages are compressed one by
one (``--compression-mode message``) has each message decompressed as it is read.

What the player makes of the messages:

- **Stamps** are the messages' header stamps (the time of the measurement), or the
  bag's receive time where a header stamp is zero. Stamps going backwards on a topic
  are an error.
- **Scans**: beam ``i`` at ``angle_min + i * angle_increment`` (double precision from
  the message's float32 fields); ranges as recorded (float32 values), except that a
  reading below ``range_min`` becomes ``nan`` (invalid) and one above ``range_max``
  ``inf`` (no return), as REP 117 reads them; the filter skips both. A scan with no
  ranges is an error.
- **Odometry** comes from a ``nav_msgs/msg/Odometry`` topic, or from the transforms on a
  ``tf2_msgs/msg/TFMessage`` topic (``/tf``): those from the frame ``odom`` (REP 105) to
  the robot base, the base being the frame they lead to (of several, the one the scans'
  frame hangs from in ``/tf_static``). A bag without ``/odom`` but with ``/tf`` uses
  ``/tf`` (a note says so). It is matched to each scan by time: the odometry pose at
  the scan's stamp, interpolated between the two odometry messages around it (linear in
  x and y, along the shorter arc in theta; an odometry message at the scan's very stamp
  is taken as it is). Scans before the first or after the last odometry message are
  dropped (and counted in ``RosbagLog.notes``). As in GMapping's ROS node, odometry
  reaches the filter only through the scans (``CarmenLog.odometry`` stays empty).
- **Ground truth** (optional, ``truth_topic``: ``nav_msgs/msg/Odometry`` or
  ``geometry_msgs/msg/PoseStamped``) is matched to the scans the same way; scans outside
  its time span are dropped as well. With it the run's figures hold ATE and RPE, as a
  corrected CARMEN log's do.
- **The laser's offset** from the robot base (the odometry's ``child_frame_id``) comes
  from ``/tf_static`` when it holds a chain of transforms from the base to the scans'
  ``frame_id``; otherwise it is taken as zero and a note says so. The filter tracks the
  laser's pose, as a CARMEN log's FLASER pose is the laser's: odometry and ground truth
  are the base poses moved by that offset (with a zero offset they are used exactly as
  read). A laser mounted upside down (rolled or pitched 180 degrees, within
  ``MAX_TILT_DEG``) still scans the level plane, mirrored: its scans are read mirrored
  (the ranges in reverse order, the angles negated) and a note says so. A laser that is
  not level with the base (rolled or pitched more than ``MAX_TILT_DEG`` from either) is
  an error: its beams do not lie in the plane the filter maps.

Every fault of the recording (not a ROS bag, a topic missing or of the wrong
type, an empty scan, no finite range in any scan, time going backwards, no scan within
the odometry's span) is a
``RosbagError`` with a one-line message naming the recording.
"""

from __future__ import annotations

import contextlib
import math
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from agents.robot.events import LaserScan
from agents.robot.motion_model import compose, wrap_angle
from agents.sim.carmen import CarmenLog

FloatArray = NDArray[np.float64]

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOM_TYPE = "nav_msgs/msg/Odometry"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
TF_TYPE = "tf2_msgs/msg/TFMessage"
#: The transforms' types: tf2's, and the older ROS 1 tf package's of the same layout.
TF_TYPES = (TF_TYPE, "tf/msg/tfMessage")
TRUTH_TYPES = (ODOM_TYPE, POSE_TYPE)
DEFAULT_SCAN_TOPIC = "/scan"
DEFAULT_ODOM_TOPIC = "/odom"
TF_STATIC_TOPIC = "/tf_static"
TF_TOPIC = "/tf"
#: The frame odometry is published from (REP 105).
ODOM_FRAME = "odom"
#: Storage files the player opens on their own (a directory needs ``metadata.yaml``).
STORAGE_SUFFIXES = (".mcap", ".db3")
#: A storage file compressed whole (rosbag2's file compression).
ZSTD_SUFFIX = ".zstd"
#: The first bytes of a zstd frame (a message compressed on its own); a CDR message
#: starts with its encapsulation header (0x00 0x00/0x01 ...) instead.
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
#: A ROS 1 bag file.
ROS1_SUFFIX = ".bag"
#: What the player reads, for the messages that refuse something else.
BAG_FORMS = ("a rosbag2 directory with metadata.yaml, a .mcap or .db3 file (or one "
             "compressed, .zstd), or a ROS 1 .bag file")
#: The most a laser may be rolled or pitched against the base.
MAX_TILT_DEG = 5.0


class RosbagError(ValueError):
    """A recording the player cannot turn into a run (one line, naming the recording)."""


def is_rosbag(path: Path) -> bool:
    """Whether ``path`` looks like a ROS recording: a directory with ``metadata.yaml``,
    an ``.mcap`` / ``.db3`` file (rosbag2; also compressed, ``.mcap.zstd``) or a ``.bag``
    file (ROS 1)."""
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    storage = path.with_suffix("") if path.suffix == ZSTD_SUFFIX else path
    return storage.suffix in STORAGE_SUFFIXES or path.suffix == ROS1_SUFFIX


def bag_format(path: Path) -> str:
    """``rosbag1`` for a ROS 1 ``.bag`` file, else ``rosbag2``."""
    return "rosbag1" if path.suffix == ROS1_SUFFIX and not path.is_dir() else "rosbag2"


@dataclass(frozen=True)
class RosbagLog:
    """A read recording: the events (as the CARMEN player's), where they came from."""

    log: CarmenLog
    scan_topic: str
    odom_topic: str
    truth_topic: str | None
    laser_frame: str
    base_frame: str
    #: base -> laser (x, y, yaw); zeros when ``/tf_static`` does not give it
    laser_offset: FloatArray
    #: where the offset came from: ``/tf_static``, ``same frame`` or ``none``
    offset_source: str
    #: what the reader did that the user should know (dropped scans, a zero offset)
    notes: list[str] = field(default_factory=list)
    #: the laser is mounted upside down: its scans were read mirrored
    mirrored: bool = False
    #: ``rosbag2`` or ``rosbag1`` (``bag_format``)
    format: str = "rosbag2"

    def reading(self) -> dict[str, Any]:
        """How the recording was read (its topics, frames and laser offset), as a
        session records it and `jisa slam run` reports it."""
        return {"format": self.format, "scan_topic": self.scan_topic,
                "odom_topic": self.odom_topic, "truth_topic": self.truth_topic,
                "base_frame": self.base_frame, "laser_frame": self.laser_frame,
                "laser_offset": [float(v) for v in self.laser_offset],
                "laser_offset_source": self.offset_source, "laser_mirrored": self.mirrored}


def quaternion_of_yaw(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    """The heading (rotation about z) of a quaternion, in (-pi, pi]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _rotation(x: float, y: float, z: float, w: float) -> FloatArray:
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0 or not math.isfinite(n):
        raise ValueError("a transform's rotation is not a quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ], dtype=np.float64)


def _stamp_ns(msg: Any, bag_ns: int) -> int:
    s = msg.header.stamp
    ns = int(s.sec) * 1_000_000_000 + int(s.nanosec)
    return ns if ns != 0 else int(bag_ns)


def _frame(name: str) -> str:
    return name.lstrip("/")


def _pose2d(pose: Any) -> tuple[float, float, float]:
    q = pose.orientation
    return (float(pose.position.x), float(pose.position.y),
            yaw_of_quaternion(float(q.x), float(q.y), float(q.z), float(q.w)))


@dataclass(frozen=True)
class _Scan:
    stamp_ns: int
    ranges: FloatArray
    angles: FloatArray
    frame: str


def _scan_of(msg: Any, stamp_ns: int, index: int, where: str,
             angles: dict[tuple[float, float, int], FloatArray]) -> _Scan:
    """The scan of a LaserScan message; its beam angles from `angles` when an earlier
    scan had the same geometry (one read-only array for all of them)."""
    raw = np.asarray(msg.ranges, dtype=np.float32)
    if raw.size == 0:
        raise RosbagError(f"{where}: scan {index} (stamp {stamp_ns} ns) has no ranges")
    inc = float(np.float32(msg.angle_increment))
    a0 = float(np.float32(msg.angle_min))
    if not (math.isfinite(inc) and math.isfinite(a0)) or (raw.size > 1 and inc == 0):
        raise RosbagError(f"{where}: scan {index} (stamp {stamp_ns} ns) has no beam geometry "
                          f"(angle_min {a0}, angle_increment {inc})")
    ranges = raw.astype(np.float64)
    rmin, rmax = float(np.float32(msg.range_min)), float(np.float32(msg.range_max))
    with np.errstate(invalid="ignore"):
        if math.isfinite(rmin) and rmin > 0:
            ranges[ranges < rmin] = math.nan
        if math.isfinite(rmax) and rmax > 0:
            ranges[ranges > rmax] = math.inf
    beams = angles.get((a0, inc, raw.size))
    if beams is None:
        beams = angles[(a0, inc, raw.size)] = a0 + np.arange(raw.size, dtype=np.float64) * inc
        beams.flags.writeable = False
    return _Scan(stamp_ns, ranges, beams, _frame(str(msg.header.frame_id)))


def interpolate_poses(stamps: Sequence[int], poses: FloatArray, at: Sequence[int]
                      ) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Poses (K, 3) at the times ``at`` from poses at sorted ``stamps`` (ns): linear in x,
    y, along the shorter arc in theta; a pose at the very time is taken as it is. Returns
    the poses and which times lie within ``stamps`` (the others are nan)."""
    t = np.asarray(stamps, dtype=np.int64)
    q = np.asarray(at, dtype=np.int64)
    out = np.full((len(q), 3), math.nan)
    inside = np.zeros(len(q), dtype=np.bool_)
    if len(t) == 0:
        return out, inside
    hi = np.searchsorted(t, q, side="right") - 1  # the last stamp <= each time
    known = hi >= 0
    exact = known & (t[np.maximum(hi, 0)] == q)
    between = known & ~exact & (hi + 1 < len(t))
    out[exact] = poses[hi[exact]]
    h = hi[between]
    f = (q[between] - t[h]).astype(np.float64) / (t[h + 1] - t[h]).astype(np.float64)
    p0, p1 = poses[h], poses[h + 1]
    out[between, :2] = p0[:, :2] + f[:, None] * (p1[:, :2] - p0[:, :2])
    out[between, 2] = wrap_angle(p0[:, 2] + f * wrap_angle(p1[:, 2] - p0[:, 2]))
    inside[exact | between] = True
    return out, inside


def _laser_offset(transforms: list[tuple[str, str, FloatArray, FloatArray]], base: str,
                  laser: str, where: str) -> tuple[FloatArray, bool] | None:
    """(base -> laser (x, y, yaw), mirrored) through the static transforms (parent,
    child, t, R), or None when they do not connect the two frames. Mirrored: the laser
    is upside down, and a beam at angle ``a`` in its frame points at ``yaw - a`` in the
    base's plane (``yaw`` the angle of the laser's x axis there)."""
    if base == laser:
        return np.zeros(3), False
    # Each frame's parent: walk both frames up to the root and meet.
    parent = {child: (par, t, r) for par, child, t, r in transforms}

    def chain(frame: str) -> list[tuple[str, FloatArray, FloatArray]]:
        """root -> frame as a pose of each ancestor: [(ancestor, t, R)], frame first."""
        out: list[tuple[str, FloatArray, FloatArray]] = [(frame, np.zeros(3), np.eye(3))]
        seen = {frame}
        while frame in parent:
            par, t, r = parent[frame]
            if par in seen:
                break
            seen.add(par)
            # pose of the original frame in `par` = (t, R) o (pose in `frame`)
            _, t0, r0 = out[-1]
            out.append((par, t + r @ t0, r @ r0))
            frame = par
        return out

    up_laser, up_base = chain(laser), chain(base)
    base_in = {name: (t, r) for name, t, r in up_base}
    for name, t_l, r_l in up_laser:
        if name in base_in:
            t_b, r_b = base_in[name]
            # laser in base = inverse(base in common) o (laser in common)
            r = r_b.T @ r_l
            t = r_b.T @ (t_l - t_b)
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(r[2, 2])))))
            mirrored = tilt > 90.0  # the laser's z axis points down: upside down
            off_level = 180.0 - tilt if mirrored else tilt
            if off_level > MAX_TILT_DEG:
                how = f"{off_level:.1f} deg off upside down" if mirrored else \
                    f"tilted {tilt:.1f} deg"
                raise RosbagError(
                    f"{where}: the laser frame {laser!r} is {how} against the base frame "
                    f"{base!r} in {TF_STATIC_TOPIC} (at most {MAX_TILT_DEG:g} deg from level "
                    "or from upside down: the filter maps a level scan)")
            return np.array([t[0], t[1], math.atan2(r[1, 0], r[0, 0])]), mirrored
    return None


def _topic_list(topics: dict[str, Any]) -> str:
    return ", ".join(f"{name} ({info.msgtype})" for name, info in sorted(topics.items())) or \
        "no topics at all"


def read_rosbag(path: str | Path, *, scan_topic: str = DEFAULT_SCAN_TOPIC,
                odom_topic: str | None = None, truth_topic: str | None = None
                ) -> RosbagLog:
    """Read a ROS recording (rosbag2 directory, ``.mcap`` or ``.db3`` file, also
    zstd-compressed; ROS 1 ``.bag``) and prepare its events.
    ``odom_topic`` None: ``/odom``, or ``/tf`` when the bag has no ``/odom``."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    where = str(p)
    if not p.exists():
        raise RosbagError(f"{where}: no such recording")
    if not is_rosbag(p):
        raise RosbagError(f"{where}: not a ROS bag ({BAG_FORMS})")
    fmt = bag_format(p)
    try:
        with contextlib.ExitStack() as stack:
            if p.is_file() and p.suffix == ZSTD_SUFFIX:
                p = _decompressed(p, Path(stack.enter_context(tempfile.TemporaryDirectory(
                    prefix="jisa-bag-"))))
            reader = stack.enter_context(
                AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE)))
            read = _read(reader, where, scan_topic, odom_topic, truth_topic,
                         compressed_messages=fmt == "rosbag2")
        return replace(read, format=fmt)
    except RosbagError:
        raise
    except Exception as exc:  # rosbags' own errors: a damaged or foreign file
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise RosbagError(f"{where}: cannot read the recording: {text}") from None


def _zstd() -> Any:
    """The zstd module rosbags itself reads compressed bags with (the standard library's
    from Python 3.14, its backport before)."""
    try:
        from compression import zstd
    except ImportError:
        from backports import zstd
    return zstd


def _decompressed(path: Path, into: Path) -> Path:
    """A whole-file zstd-compressed storage file decompressed into the directory
    ``into``: the storage file there (its name without ``.zstd``)."""
    out = into / path.with_suffix("").name
    with path.open("rb") as src, _zstd().open(src, "rb") as plain, out.open("wb") as dst:
        shutil.copyfileobj(plain, dst)
    return out


def _plain(raw: bytes | memoryview) -> bytes | memoryview:
    """A rosbag2 message as CDR: decompressed if it is a zstd frame (a storage file
    whose messages were compressed one by one, read without its ``metadata.yaml``)."""
    return _zstd().decompress(bytes(raw)) if bytes(raw[:4]) == ZSTD_MAGIC else raw


def _read(reader: Any, where: str, scan_topic: str, asked_odom: str | None,
          truth_topic: str | None, compressed_messages: bool = False) -> RosbagLog:
    topics: dict[str, Any] = reader.topics
    notes: list[str] = []
    odom_topic = asked_odom or DEFAULT_ODOM_TOPIC
    if (asked_odom is None and odom_topic not in topics
            and TF_TOPIC in topics and topics[TF_TOPIC].msgtype in TF_TYPES):
        odom_topic = TF_TOPIC
        notes.append(f"no {DEFAULT_ODOM_TOPIC}: the odometry is the {ODOM_FRAME} -> base "
                     f"transform on {TF_TOPIC}")
    wanted: list[tuple[str, tuple[str, ...], str]] = [
        (scan_topic, (SCAN_TYPE,), "--scan-topic"),
        (odom_topic, (ODOM_TYPE, *TF_TYPES), "--odom-topic")]
    if truth_topic is not None:
        wanted.append((truth_topic, TRUTH_TYPES, "--truth-topic"))
    for topic, types, flag in wanted:
        if topic not in topics:
            raise RosbagError(f"{where}: no topic {topic} ({flag}); the bag has "
                              f"{_topic_list(topics)}")
        if topics[topic].msgtype not in types:
            raise RosbagError(f"{where}: topic {topic} is {topics[topic].msgtype}, not "
                              f"{' or '.join(types)} ({flag})")
    # Each message is reduced to what the player needs as it is read (a scan's ranges and
    # angles, a pose, the odom frame's transforms): a long bag's messages are not held.
    poses: dict[str, list[_PoseItem]] = {t: [] for t, _, _ in wanted[1:]}
    tf_items: list[tuple[int, Any]] = []
    static: list[Any] = []
    scans: list[_Scan] = []
    angles: dict[tuple[float, float, int], FloatArray] = {}  # shared by scans alike
    conns = [c for c in reader.connections if c.topic in {t for t, _, _ in wanted}
             or (c.topic == TF_STATIC_TOPIC and c.msgtype in TF_TYPES)]
    for conn, bag_ns, raw in reader.messages(connections=conns):
        msg = reader.deserialize(_plain(raw) if compressed_messages else raw, conn.msgtype)
        if conn.topic == TF_STATIC_TOPIC:
            static.append(msg)
        elif conn.topic == scan_topic:
            stamp = _stamp_ns(msg, bag_ns)
            if scans and stamp < scans[-1].stamp_ns:
                raise RosbagError(f"{where}: time goes backwards on {scan_topic}: scan "
                                  f"{len(scans)} is stamped {stamp} ns, after a scan stamped "
                                  f"{scans[-1].stamp_ns} ns")
            scans.append(_scan_of(msg, stamp, len(scans), where, angles))
        elif conn.msgtype in TF_TYPES:
            tf_items += [(int(bag_ns), tr) for tr in msg.transforms
                         if _frame(str(tr.header.frame_id)) == ODOM_FRAME]
        else:
            poses[conn.topic].append(_pose_item(msg, int(bag_ns)))
    if not scans:
        raise RosbagError(f"{where}: topic {scan_topic} has no messages")
    if not any(np.isfinite(sc.ranges).any() for sc in scans):
        raise RosbagError(f"{where}: no scan on {scan_topic} holds a single finite range: "
                          "nothing to map")

    laser = scans[0].frame
    transforms = []
    for msg in static:
        for tr in msg.transforms:
            q = tr.transform.rotation
            try:
                rot = _rotation(float(q.x), float(q.y), float(q.z), float(q.w))
            except ValueError:
                continue
            v = tr.transform.translation
            transforms.append((_frame(str(tr.header.frame_id)), _frame(str(tr.child_frame_id)),
                               np.array([float(v.x), float(v.y), float(v.z)]), rot))
    if topics[odom_topic].msgtype in TF_TYPES:
        odom_stamps, odom_poses, base = _tf_poses(tf_items, odom_topic, where, transforms,
                                                  laser)
    else:
        odom_stamps, odom_poses, base = _poses(poses[odom_topic], odom_topic, where)
    base = _frame(base) or "base_link"
    found = _laser_offset(transforms, base, laser, where) if laser else None
    offset, mirrored = found if found is not None else (np.zeros(3), False)
    if mirrored:
        notes.append(f"the laser frame {laser!r} is upside down against the base frame "
                     f"{base!r} in {TF_STATIC_TOPIC}: its scans are read mirrored")
    if laser == base:
        source = "same frame"
    elif found is None:
        source = "none"
        notes.append(f"no {TF_STATIC_TOPIC} transform from the base frame {base!r} to the laser "
                     f"frame {laser!r}: the laser's offset is taken as zero" if laser else
                     "the scans name no frame: the laser's offset is taken as zero")
    else:
        source = TF_STATIC_TOPIC

    stamps = [s.stamp_ns for s in scans]
    odom, inside = interpolate_poses(odom_stamps, odom_poses, stamps)
    if not inside.any():
        raise RosbagError(
            f"{where}: no scan on {scan_topic} lies within the time span of {odom_topic} "
            f"(scans {stamps[0]}..{stamps[-1]} ns, odometry {odom_stamps[0]}.."
            f"{odom_stamps[-1]} ns)")
    dropped = int(np.count_nonzero(~inside))
    if dropped:
        notes.append(f"{dropped} scan(s) outside the time span of {odom_topic} dropped")
    truth: FloatArray | None = None
    if truth_topic is not None:
        t_stamps, t_poses, _ = _poses(poses[truth_topic], truth_topic, where)
        truth, t_inside = interpolate_poses(t_stamps, t_poses, stamps)
        outside = int(np.count_nonzero(inside & ~t_inside))
        if outside:
            notes.append(f"{outside} scan(s) outside the time span of {truth_topic} dropped")
        inside &= t_inside
        if not inside.any():
            raise RosbagError(f"{where}: no scan lies within the time spans of both "
                              f"{odom_topic} and {truth_topic}")
    keep = np.flatnonzero(inside)
    moved = bool(np.any(offset != 0))
    odom = odom[keep]
    if moved:
        odom = compose(odom, offset)
    if truth is not None:
        truth = truth[keep]
        if moved:
            truth = compose(truth, offset)
    # An upside-down laser's beam at angle a points at -a in a level laser's frame at
    # the offset's yaw: the ranges in reverse order, so the angles still increase.
    events = [LaserScan(scans[i].stamp_ns, scans[i].ranges[::-1].copy(),
                        -scans[i].angles[::-1], odom[j]) if mirrored else
              LaserScan(scans[i].stamp_ns, scans[i].ranges, scans[i].angles, odom[j])
              for j, i in enumerate(keep)]
    log = CarmenLog(events, [], truth, False, len(scans[keep[0]].ranges))
    return RosbagLog(log, scan_topic, odom_topic, truth_topic, laser, base, offset, source,
                     notes, mirrored)


def _tf_poses(items: list[tuple[int, Any]], topic: str, where: str,
              static: list[tuple[str, str, FloatArray, FloatArray]], laser: str,
              ) -> tuple[list[int], FloatArray, str]:
    """Stamps, (x, y, yaw) poses and the base frame of the odometry on a TFMessage topic:
    the transforms from ``ODOM_FRAME`` to the base. The base is the one child frame of
    ``ODOM_FRAME`` there or, of several, the one the laser frame hangs from in
    ``static``; when ``static`` gives the laser a parent, the base must be one it hangs
    from. Only the base's series is checked (time order, finite values)."""
    by_child: dict[str, list[tuple[int, Any]]] = {}
    for bag_ns, tr in items:  # (bag time, a transform from ODOM_FRAME)
        by_child.setdefault(_frame(str(tr.child_frame_id)), []).append((bag_ns, tr))
    if not by_child:
        raise RosbagError(f"{where}: no transform from the frame {ODOM_FRAME!r} on {topic}: "
                          "no odometry (--odom-topic)")
    children = sorted(by_child)
    placed = bool(laser) and any(child == laser for _, child, _, _ in static)
    if len(children) > 1 or placed:
        held = [c for c in children if laser and _laser_offset(static, c, laser, where)
                is not None]
        if len(held) != 1:
            raise RosbagError(f"{where}: {topic} has transforms from {ODOM_FRAME!r} to "
                              f"{', '.join(children)}, and the laser frame {laser!r} hangs "
                              f"from {'none' if not held else 'several'} of them in "
                              f"{TF_STATIC_TOPIC}: which is the base is not known")
        children = held
    base = children[0]
    stamps: list[int] = []
    poses: list[tuple[float, float, float]] = []
    for bag_ns, tr in by_child[base]:
        stamp = _stamp_ns(tr, bag_ns)
        if stamps and stamp < stamps[-1]:
            raise RosbagError(f"{where}: time goes backwards on {topic}: the transform "
                              f"{ODOM_FRAME} -> {base} is stamped {stamp} ns, after one "
                              f"stamped {stamps[-1]} ns")
        t, q = tr.transform.translation, tr.transform.rotation
        xyt = (float(t.x), float(t.y),
               yaw_of_quaternion(float(q.x), float(q.y), float(q.z), float(q.w)))
        if not all(math.isfinite(v) for v in xyt):
            raise RosbagError(f"{where}: a transform {ODOM_FRAME} -> {base} on {topic} is "
                              "not finite")
        stamps.append(stamp)
        poses.append(xyt)
    return stamps, np.array(poses, dtype=np.float64).reshape(-1, 3), base


class _PoseItem(NamedTuple):
    """What the player keeps of an Odometry / PoseStamped message."""

    stamp_ns: int
    pose: tuple[float, float, float]
    child: str  # an Odometry's child_frame_id; "" for a PoseStamped


def _pose_item(msg: Any, bag_ns: int) -> _PoseItem:
    odometry = hasattr(msg, "child_frame_id")
    return _PoseItem(_stamp_ns(msg, bag_ns), _pose2d(msg.pose.pose if odometry else msg.pose),
                     str(msg.child_frame_id) if odometry else "")


def _poses(items: list[_PoseItem], topic: str, where: str
           ) -> tuple[list[int], FloatArray, str]:
    """Stamps, (x, y, yaw) poses and the child frame of an Odometry / PoseStamped topic."""
    stamps: list[int] = []
    poses: list[tuple[float, float, float]] = []
    child = ""
    for k, (stamp, xyt, frame) in enumerate(items):
        if stamps and stamp < stamps[-1]:
            raise RosbagError(f"{where}: time goes backwards on {topic}: message {k} is "
                              f"stamped {stamp} ns, after one stamped {stamps[-1]} ns")
        if not all(math.isfinite(v) for v in xyt):
            raise RosbagError(f"{where}: message {k} on {topic} has a non-finite pose")
        child = child or frame
        stamps.append(stamp)
        poses.append(xyt)
    if not stamps:
        raise RosbagError(f"{where}: topic {topic} has no messages")
    return stamps, np.array(poses, dtype=np.float64).reshape(-1, 3), child
