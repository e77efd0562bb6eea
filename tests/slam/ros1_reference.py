"""Write a ROS 1 bag with ROS 1's own ``rosbag`` and message classes (Debian's
python3-rosbag), to check that what a real ROS 1 install records is what the player reads;
and read one with them, to check that what we write is what ROS 1 reads.

Run by a Python that has them (not the project's environment). Writing: the recording
comes as JSON on standard input, the bag path and the chunk compression (none, bz2, lz4)
are the arguments. Reading (``read BAG``): prints JSON of what ROS 1 makes of the bag
(`read`). The JSON holds ``scans`` ([stamp_ns, angle_min, angle_max, angle_increment, ranges...]),
``odom`` and ``truth`` ([stamp_ns, x, y, yaw]) and ``laser`` ([x, y, z, yaw] of the laser
in base_link, written once on /tf_static). Standard library and ROS 1 only: no numpy."""

from __future__ import annotations

import json
import math
import sys

import genpy  # type: ignore[import-not-found]
import rosbag  # type: ignore[import-not-found]
from geometry_msgs.msg import (  # type: ignore[import-not-found]
    Point,
    Pose,
    PoseStamped,
    PoseWithCovariance,
    Quaternion,
    TransformStamped,
    Twist,
    TwistWithCovariance,
    Vector3,
)
from nav_msgs.msg import Odometry  # type: ignore[import-not-found]
from sensor_msgs.msg import LaserScan  # type: ignore[import-not-found]
from std_msgs.msg import Header  # type: ignore[import-not-found]
from tf2_msgs.msg import TFMessage  # type: ignore[import-not-found]


def stamp(ns: int) -> genpy.Time:
    return genpy.Time(ns // 1_000_000_000, ns % 1_000_000_000)


def quaternion(yaw: float) -> Quaternion:
    return Quaternion(0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def pose(x: float, y: float, yaw: float) -> Pose:
    return Pose(Point(x, y, 0.0), quaternion(yaw))


def main(path: str, compression: str) -> None:
    rec = json.load(sys.stdin)
    with rosbag.Bag(path, "w", compression=compression) as bag:
        x, y, z, yaw = rec["laser"]
        link = TransformStamped(header=Header(0, stamp(0), "base_link"), child_frame_id="laser")
        link.transform.translation = Vector3(x, y, z)
        link.transform.rotation = quaternion(yaw)
        bag.write("/tf_static", TFMessage([link]), stamp(0))
        items = ([(row[0], 0, k, row) for k, row in enumerate(rec["scans"])]
                 + [(row[0], 1, k, row) for k, row in enumerate(rec["odom"])]
                 + [(row[0], 2, k, row) for k, row in enumerate(rec["truth"])])
        for ns, kind, seq, row in sorted(items):
            t = stamp(ns)
            if kind == 0:
                msg = LaserScan(Header(seq, t, "laser"), row[1], row[2], row[3], 0.0, 0.0,
                                0.0, 100.0, row[4:], [])
                bag.write("/scan", msg, t)
            elif kind == 1:
                msg = Odometry(Header(seq, t, "odom"), "base_link",
                               PoseWithCovariance(pose(*row[1:]), [0.0] * 36),
                               TwistWithCovariance(Twist(), [0.0] * 36))
                bag.write("/odom", msg, t)
            else:
                bag.write("/truth", PoseStamped(Header(seq, t, "map"), pose(*row[1:])), t)


def _plain(value: object) -> object:
    """A decoded ROS 1 message as JSON values (its slots, recursively)."""
    if hasattr(value, "__slots__"):
        return {k: _plain(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, bytes):
        return list(value)
    if isinstance(value, genpy.Time):
        return [value.secs, value.nsecs]
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def read(path: str) -> None:
    """Every connection (topic, type, whether its MD5 sum is the installed message
    package's, latching, callerid) and every message (topic, time, fields) as ROS 1's
    rosbag reads them from the definitions the bag carries."""
    import importlib

    with rosbag.Bag(path) as bag:
        conns = []
        for c in bag._connections.values():
            pkg, name = c.datatype.split("/")
            installed = getattr(importlib.import_module(f"{pkg}.msg"), name)._md5sum
            conns.append({"topic": c.topic, "type": c.datatype, "md5_installed":
                          c.md5sum == installed,
                          "latching": (c.header.get("latching") or b"").decode(),
                          "callerid": (c.header.get("callerid") or b"").decode()})
        messages = [{"topic": topic, "t": [t.secs, t.nsecs], "msg": _plain(msg)}
                    for topic, msg, t in bag.read_messages()]
    json.dump({"connections": conns, "messages": messages}, sys.stdout)


if __name__ == "__main__":
    if sys.argv[1] == "read":
        read(sys.argv[2])
    else:
        main(sys.argv[1], sys.argv[2])
