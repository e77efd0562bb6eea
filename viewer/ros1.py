"""A recording or a laser log as a ROS 1 bag: `jisa export --ros1 -o OUT.bag` writes the
messages of the ROS 2 export (`viewer.ros2` for a session, `viewer.ros2_log` for a CARMEN
log: the same topics, frames, stamps and values) as ROS 1 Noetic messages in a ROS 1 bag
file (bz2-compressed chunks: ROS 1's own lz4 reader rejects the lz4 chunks `rosbags`
writes; written with the `rosbags` library), which `rosbag play`
plays into rviz, slam_gmapping, cartographer_ros or amcl, and which `jisa slam run
OUT.bag` reads back.

Where ROS 1's messages differ from ROS 2's, the bag follows ROS 1:

- every header gains `seq`, numbered per topic from 0;
- the text log is `rosgraph_msgs/Log` on `/rosout` (levels 1, 2, 4, 8 for DEBUG, INFO,
  WARNING, ERROR), its header stamped as the ROS 2 message's `stamp`;
- the topics a late subscriber must get (`/tf_static`, the maps) are recorded latched,
  as ROS 1 publishes them.

A ROS 1 bag has no place for the recording's metadata records (the ROS 2 bag's
`custom_data`): they are not written. Each message's type carries the MD5 sum of its
definition, which `rosbag play` announces and ROS 1 subscribers check: the definitions
are Noetic's, so the sums are those of the installed packages.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from agents.sim.carmen import CarmenLog
from bus_schema import Envelope
from viewer.ros2 import LATCHED, RosMessage

#: ROS 2's rcl_interfaces/msg/Log levels to ROS 1's rosgraph_msgs/Log levels.
LOG_LEVELS = {10: 1, 20: 2, 30: 4, 40: 8, 50: 16}
LOG_TYPE = "rosgraph_msgs/msg/Log"


def typestore1() -> Any:
    """ROS 1 Noetic's types, and tf2's TFMessage, which that store leaves out (its
    definition is tf2_msgs' own, so its MD5 sum is the package's)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                      "tf2_msgs/msg/TFMessage"))
    return store


@dataclasses.dataclass
class Ros1Converter:
    """ROS 2 messages (of `viewer.ros2`) as the ROS 1 messages of the same fields."""

    store: Any
    seq: dict[str, int] = dataclasses.field(default_factory=dict)

    def convert(self, rm: RosMessage) -> tuple[str, Any]:
        """(ROS 1 type, message) of `rm`; its headers numbered on its topic."""
        seq = self.seq.get(rm.topic, 0)
        self.seq[rm.topic] = seq + 1
        if rm.msgtype == "rcl_interfaces/msg/Log":
            m = rm.msg
            t = self.store.types
            header = t["std_msgs/msg/Header"](seq=seq, stamp=self._copy(m.stamp, seq),
                                              frame_id="")
            return LOG_TYPE, t[LOG_TYPE](header=header, level=LOG_LEVELS.get(int(m.level), 2),
                                         name=m.name, msg=m.msg, file=m.file,
                                         function=m.function, line=int(m.line), topics=[])
        return rm.msgtype, self._copy(rm.msg, seq)

    def _copy(self, msg: Any, seq: int) -> Any:
        cls = self.store.types[msg.__msgtype__]
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name == "__msgtype__" or f.name.isupper():  # the type, ROS constants
                continue
            if f.name == "seq":
                values["seq"] = seq
                continue
            v = getattr(msg, f.name)
            values[f.name] = (self._copy(v, seq) if hasattr(v, "__msgtype__") else
                              [self._copy(x, seq) if hasattr(x, "__msgtype__") else x
                               for x in v] if isinstance(v, list) else v)
        return cls(**values)


def write_bag1(messages: Iterable[RosMessage], out: str | Path) -> dict[str, int]:
    """Write `messages` (ROS 2 messages in time order) as the ROS 1 bag file `out`,
    which must not exist; nothing is left of it on a failure. Returns how many messages
    each topic holds."""
    from rosbags.rosbag1 import Writer

    store = typestore1()
    convert = Ros1Converter(store)
    path = Path(out)
    counts: dict[str, int] = {}
    writer = Writer(path)
    writer.set_compression(Writer.CompressionFormat.BZ2)
    writer.open()  # WriterError when `out` exists: not ours to remove
    try:
        connections: dict[str, Any] = {}
        for rm in messages:
            msgtype, msg = convert.convert(rm)
            conn = connections.get(rm.topic)
            if conn is None:
                conn = connections[rm.topic] = writer.add_connection(
                    rm.topic, msgtype, typestore=store, callerid="/jisa_export",
                    latching=1 if rm.topic in LATCHED else None)
            writer.write(conn, rm.stamp_ns, store.serialize_ros1(msg, msgtype))
            counts[rm.topic] = counts.get(rm.topic, 0) + 1
        writer.close()
    except BaseException:  # a full disk, Ctrl-C: no half-written bag is left
        with contextlib.suppress(Exception):  # closing a failed bag: it goes anyway
            writer.close()
        path.unlink(missing_ok=True)
        raise
    return counts


def export(events: Iterable[Envelope], out: str | Path,
           grid_every_ns: int = 1_000_000_000) -> dict[str, int]:
    """The ROS 1 bag of a recording's `events`: the ROS 2 export's messages."""
    from viewer.ros2 import project, typestore

    return write_bag1(project(events, typestore(), grid_every_ns), out)


def export_log(log: CarmenLog, out: str | Path) -> dict[str, int]:
    """The ROS 1 bag of a laser log: the messages of its ROS 2 bag (`viewer.ros2_log`)."""
    from viewer.ros2 import typestore
    from viewer.ros2_log import check_log, log_messages

    check_log(log)
    return write_bag1(log_messages(log, typestore()), out)
