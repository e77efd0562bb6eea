"""A laser log as a ROS 2 bag: `jisa export LOG --ros2 -o DIR` turns a CARMEN log into
the rosbag2 directory a ROS 2 SLAM node (slam_toolbox, Cartographer, GMapping's ports)
plays, with the same scans and odometry `jisa slam run LOG` feeds our filter, so that a
run of either on the same data can be compared; `jisa slam run DIR --truth-topic
/slam/truth/pose` reads it back and gives the run of the log (to float32's precision).

The messages are those of a session's export (`viewer.ros2`), stamped with the log's own
times:

- `/scan` (`sensor_msgs/msg/LaserScan`, frame `laser`): each scan, its beams at the
  log's angles; a no-return or invalid reading (inf) as +inf, `range_max` past the
  longest reading and the filter's longest usable beam (`log_world.no_return_range`).
- `/odom` (`nav_msgs/msg/Odometry`) and `/tf` (`odom` -> `base_link`): the odometry pose
  at each scan, the one `jisa slam run LOG` uses: a raw log's as logged, a corrected
  log's synthesised from its trajectory with the noise seed (`agents.sim.carmen`).
- `/tf_static`: `base_link` -> `laser`, the identity (a CARMEN FLASER pose is the
  laser's).
- `/slam/truth/pose` (`geometry_msgs/msg/PoseStamped`, frame `map`): a corrected log's
  trajectory, the reference for ATE and RPE.

The bag's `custom_data` says where it came from (`jisa.log`: the log's name, its kind,
the noise seed, the scans).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from agents.sim.carmen import CarmenLog
from agents.sim.log_world import no_return_range
from bus_schema.slam import SlamScan
from viewer.ros2 import Messages, Ros2Projection, RosMessage, typestore, write_bag

TRUTH_TOPIC = "/slam/truth/pose"


def log_messages(log: CarmenLog, store: Any) -> Iterator[RosMessage]:
    """Every message of the bag of `log`, in time order."""
    fold = Ros2Projection(Messages(store.types))
    yield fold.static(log.scans[0].stamp_ns)  # the bag starts with the log, not at 0
    miss = no_return_range(np.concatenate([s.ranges for s in log.scans]))
    for k, s in enumerate(log.scans):
        ranges = np.where(np.isinf(s.ranges), miss, s.ranges)  # nan stays invalid
        body = SlamScan(k, ranges, float(s.angles[0]), float(s.angles[1] - s.angles[0]),
                        miss, (float(s.odom[0]), float(s.odom[1]), float(s.odom[2])))
        yield from fold.scan(s.stamp_ns, body)
        if log.ground_truth is not None:
            yield RosMessage(TRUTH_TOPIC, "geometry_msgs/msg/PoseStamped", s.stamp_ns,
                             fold.messages.pose_stamped(s.stamp_ns, log.ground_truth[k]))


def check_log(log: CarmenLog) -> None:
    """ValueError, one line, for a log its bag cannot hold."""
    if len(log.scans) == 0:
        raise ValueError("the log has no scans")
    if any(len(s.angles) < 2 for s in log.scans):
        raise ValueError("a scan of the log has fewer than two beams")


def export_log(log: CarmenLog, out: str | Path, about: dict[str, Any]) -> dict[str, int]:
    """Write the bag of `log` as the rosbag2 directory `out` (which must not exist),
    `about` its `jisa.log` custom data. Returns how many messages each topic holds."""
    check_log(log)
    store = typestore()
    return write_bag(log_messages(log, store), store, out, [("jisa.log", about)])
