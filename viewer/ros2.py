"""A recording as a ROS 2 bag: `jisa export --ros2 -o DIR` writes a rosbag2 directory
(MCAP storage, CDR messages of the ROS 2 Humble definitions, written with the `rosbags`
library) that `ros2 bag play` plays into rviz2, nav2 or slam_toolbox, and that
`jisa slam run DIR` reads back (`agents.sim.rosbag`).

Frames as REP 105: `map` -> `odom` -> `base_link`; the scans' frame `laser` is
`base_link` itself (the robot's laser is at its centre), said once on `/tf_static`.

Topics (type; what):

- `/scan` (`sensor_msgs/msg/LaserScan`): each `slam.scan` in `laser`, ranges as float32,
  a miss (the scan's `max_range`) as +inf, REP 117's "no return"; `range_max` the
  scan's `max_range`.
- `/odom` (`nav_msgs/msg/Odometry`): each scan's odometry pose, `odom` -> `base_link`;
  the twist the mean velocity since the scan before: the straight step between the two
  odometry poses, in the earlier one's `base_link`, and the turn, over the time between
  (zero at the first scan). No covariances are recorded: both are zero.
- `/tf` (`tf2_msgs/msg/TFMessage`): `odom` -> `base_link` at each scan; `map` -> `odom`
  at each estimate, again after a correction or an approval of the same scan (the
  estimate composed with the inverse of its scan's odometry, what a ROS SLAM node
  publishes).
- `/tf_static` (`tf2_msgs/msg/TFMessage`, latched): `base_link` -> `laser`, the identity.
- `/map` (`nav_msgs/msg/OccupancyGrid`, latched): the fused global map;
  `/slam/robot/map` and `/slam/headset/map` each agent's own.
- `/slam/robot/pose` (`geometry_msgs/msg/PoseWithCovarianceStamped`): the robot's
  estimate, the best particle's pose with the particles' covariance in x, y and yaw.
- `/particlecloud` (`geometry_msgs/msg/PoseArray`): the particles' poses at each
  estimate that carries them, where AMCL publishes its cloud (rviz2's PoseArray display).
- `/slam/truth/pose`, `/slam/headset/pose` (`geometry_msgs/msg/PoseStamped`): the
  simulated truth (a log's reference pose) and the headset.
- `/slam/robot/path` (`nav_msgs/msg/Path`): the SLAM result (`slam.trajectory`).
- `/rosout` (`rcl_interfaces/msg/Log`): the text log (`viewer.log_lines`), `name` the
  agent.
- `/jisa/events` (`std_msgs/msg/String`): every event except the map deltas (the grids
  carry them), as the Foxglove export's JSON.
- `/puzzle/<agent>/assembly`, `/review`, `/solved` (`sensor_msgs/msg/CompressedImage`,
  JPEG, frame the agent): the puzzle views of the Foxglove export
  (`viewer.puzzle_views`), for rqt_image_view.

Latched topics are offered transient local, so `ros2 bag play` serves them to late
subscribers (rviz2's map display, nav2).

Times: every header stamp and every message's time in the bag is the envelope's
simulated `stamp_ns`, as in the Foxglove export. Grids go out as the Foxglove export's
do (`viewer.grid_snapshots`); the recorded cell values (-1 unknown, 0 free, 100
occupied) are OccupancyGrid's own, and its layout (row-major from `info.origin`, the
grid's lower-left corner) is the recording's, so nothing is flipped or rescaled.

`Ros2Projection.project` is a function of the events seen so far; agents never see it.
The bag opens with `Ros2Projection.static`, the grids not yet sent close it (`finish`).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.robot.motion_model import compose, relative_motion
from agents.sim.rosbag import quaternion_of_yaw
from bus_schema import Envelope
from bus_schema.slam import SlamMapDelta, SlamPose, SlamScan, SlamTrajectory, SlamTruth
from viewer.estimated_scans import ScansAwaitingEstimate
from viewer.foxglove import envelope_json
from viewer.grid_snapshots import GridLayer, GridSnapshots
from viewer.log_lines import log_line
from viewer.puzzle_views import PuzzleViews

MAP, ODOM, BASE, LASER = "map", "odom", "base_link", "laser"
#: Each map layer's topic: the fused map where nav2 and rviz2 look for a map.
MAP_TOPICS = {"global": "/map", "robot": "/slam/robot/map", "headset": "/slam/headset/map"}
#: Topics whose last message a late subscriber gets (transient local durability).
LATCHED = frozenset({"/tf_static", *MAP_TOPICS.values()})
#: rcl_interfaces/msg/Log levels of the text log's.
LEVELS = {"DEBUG": 10, "INFO": 20, "WARNING": 30, "ERROR": 40}


def typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


@dataclass(frozen=True)
class RosMessage:
    """One message of the bag: its topic, type and time (simulated ns)."""

    topic: str
    msgtype: str
    stamp_ns: int
    msg: Any


# ------------------------------------------------------------------ messages


@dataclass(frozen=True)
class Messages:
    """Builders of the ROS 2 messages the export writes, over one typestore's types."""

    types: Any

    def time(self, ns: int) -> Any:
        sec, nsec = divmod(int(ns), 1_000_000_000)
        return self.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)

    def header(self, ns: int, frame: str) -> Any:
        return self.types["std_msgs/msg/Header"](stamp=self.time(ns), frame_id=frame)

    def quaternion(self, yaw: float) -> Any:
        x, y, z, w = quaternion_of_yaw(float(yaw))
        return self.types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)

    def pose(self, p: Sequence[float]) -> Any:
        t = self.types
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=0.0),
            orientation=self.quaternion(p[2]))

    def pose_stamped(self, ns: int, p: Sequence[float], frame: str = MAP) -> Any:
        return self.types["geometry_msgs/msg/PoseStamped"](header=self.header(ns, frame),
                                                           pose=self.pose(p))

    def pose_with_covariance(self, ns: int, p: Sequence[float], cov: np.ndarray[Any, Any]
                             ) -> Any:
        """A planar pose and its (x, y, yaw) covariance in ROS's 6 x 6 (x, y, z, roll,
        pitch, yaw) row-major layout."""
        full = np.zeros((6, 6))
        axes = [0, 1, 5]
        full[np.ix_(axes, axes)] = np.asarray(cov, np.float64).reshape(3, 3)
        t = self.types
        return t["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=self.header(ns, MAP), pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(p), covariance=full.reshape(36)))

    def pose_array(self, ns: int, poses: np.ndarray[Any, Any]) -> Any:
        return self.types["geometry_msgs/msg/PoseArray"](
            header=self.header(ns, MAP),
            poses=[self.pose(p) for p in np.asarray(poses, np.float64)])

    def odometry(self, ns: int, p: Sequence[float],
                 velocity: Sequence[float] = (0.0, 0.0, 0.0)) -> Any:
        """The odometry pose `p` at `ns`, moving at `velocity` (forward, left m/s,
        turn rad/s in `base_link`); covariances unknown (zero)."""
        t = self.types
        vx, vy, w = (float(v) for v in velocity)
        unknown = np.zeros(36)
        return t["nav_msgs/msg/Odometry"](
            header=self.header(ns, ODOM), child_frame_id=BASE,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(p),
                                                           covariance=unknown),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](
                    linear=t["geometry_msgs/msg/Vector3"](x=vx, y=vy, z=0.0),
                    angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=w)),
                covariance=unknown))

    def transforms(self, ns: int, links: Iterable[tuple[str, str, Sequence[float]]]) -> Any:
        """A TFMessage of planar transforms (parent, child, (x, y, yaw))."""
        t = self.types
        out = [t["geometry_msgs/msg/TransformStamped"](
            header=self.header(ns, parent), child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=0.0),
                rotation=self.quaternion(yaw)))
            for parent, child, (x, y, yaw) in links]
        return t["tf2_msgs/msg/TFMessage"](transforms=out)

    def laser_scan(self, ns: int, scan: SlamScan) -> Any:
        ranges = np.asarray(scan.ranges, np.float64)
        out = ranges.astype(np.float32)
        out[ranges >= scan.max_range] = np.inf  # REP 117: no return
        n = len(out)
        return self.types["sensor_msgs/msg/LaserScan"](
            header=self.header(ns, LASER), angle_min=float(np.float32(scan.angle_min)),
            angle_max=float(np.float32(scan.angle_min + (n - 1) * scan.angle_step)),
            angle_increment=float(np.float32(scan.angle_step)), time_increment=0.0,
            scan_time=0.0, range_min=0.0, range_max=float(np.float32(scan.max_range)),
            ranges=out, intensities=np.zeros(0, np.float32))

    def occupancy_grid(self, layer: GridLayer) -> Any:
        x0, y0, delta, rows, cols = layer.geometry
        cells = np.array(layer.grid, dtype=np.int8, copy=True)  # the fold goes on in place
        assert cells.shape == (rows, cols)
        return self.types["nav_msgs/msg/OccupancyGrid"](
            header=self.header(layer.stamp_ns, MAP),
            info=self.types["nav_msgs/msg/MapMetaData"](
                map_load_time=self.time(layer.stamp_ns), resolution=float(delta),
                width=int(cols), height=int(rows), origin=self.pose((x0, y0, 0.0))),
            data=cells.reshape(-1))

    def path(self, ns: int, poses: np.ndarray[Any, Any]) -> Any:
        return self.types["nav_msgs/msg/Path"](
            header=self.header(ns, MAP),
            poses=[self.pose_stamped(ns, p) for p in np.asarray(poses, np.float64)])

    def log(self, ns: int, level: str, name: str, text: str) -> Any:
        return self.types["rcl_interfaces/msg/Log"](
            stamp=self.time(ns), level=LEVELS[level], name=name, msg=text, file="",
            function="", line=0)

    def string(self, text: str) -> Any:
        return self.types["std_msgs/msg/String"](data=text)

    def compressed_image(self, ns: int, frame: str, jpeg: bytes) -> Any:
        return self.types["sensor_msgs/msg/CompressedImage"](
            header=self.header(ns, frame), format="jpeg",
            data=np.frombuffer(jpeg, dtype=np.uint8))


def map_to_odom(estimate: Sequence[float], odom: Sequence[float]) -> tuple[float, float,
                                                                           float]:
    """The transform map -> odom that puts base_link at `estimate` in the map when
    odometry puts it at `odom`: estimate composed with odom's inverse."""
    inverse = relative_motion(np.asarray(odom, np.float64), np.zeros(3))
    x, y, yaw = compose(np.asarray(estimate, np.float64), inverse)
    return float(x), float(y), float(yaw)


# ------------------------------------------------------------------ the projection


@dataclass
class Ros2Projection:
    """The fold of the events into ROS 2 messages: feed the events in recorded order to
    `project`, then call `finish` for the grids not yet sent."""

    messages: Messages
    grid_every_ns: int = 1_000_000_000
    grids: GridSnapshots = field(init=False)
    views: PuzzleViews = field(default_factory=PuzzleViews)
    odom: ScansAwaitingEstimate[tuple[float, float, float]] = field(
        default_factory=ScansAwaitingEstimate)
    """Each scan's odometry, for the estimates from it (map -> odom)."""
    last_odom: tuple[int, tuple[float, float, float]] | None = field(default=None, init=False)
    """The last scan's (stamp, odometry), for the velocity since."""

    def __post_init__(self) -> None:
        self.grids = GridSnapshots(self.grid_every_ns)

    def _velocity(self, ns: int, odom: tuple[float, float, float]) -> tuple[float, ...]:
        """The mean velocity since the last scan: the straight step from its odometry pose
        to `odom`, in its `base_link` (the chord of a turning robot's arc, so it has a
        sideways part), and the turn, over the time between; zero at the first scan and where no
        time passed."""
        last = self.last_odom
        if last is None or ns <= last[0]:
            return (0.0, 0.0, 0.0)
        step = relative_motion(np.asarray(last[1]), np.asarray(odom))
        return tuple(float(v) for v in step / ((ns - last[0]) * 1e-9))

    def scan(self, ns: int, b: SlamScan) -> list[RosMessage]:
        """A scan at `ns`: /scan, its odometry on /odom and odom -> base_link on /tf."""
        m = self.messages
        odom = (float(b.odom[0]), float(b.odom[1]), float(b.odom[2]))
        self.odom.add(b.scan, odom)
        velocity = self._velocity(ns, odom)
        self.last_odom = (ns, odom)
        return [RosMessage("/scan", "sensor_msgs/msg/LaserScan", ns, m.laser_scan(ns, b)),
                RosMessage("/odom", "nav_msgs/msg/Odometry", ns, m.odometry(ns, odom, velocity)),
                RosMessage("/tf", "tf2_msgs/msg/TFMessage", ns,
                           m.transforms(ns, [(ODOM, BASE, odom)]))]

    def project(self, e: Envelope) -> list[RosMessage]:
        m, b, ns = self.messages, e.body, e.stamp_ns
        out: list[RosMessage] = []
        if not isinstance(b, SlamMapDelta):
            out.append(RosMessage("/jisa/events", "std_msgs/msg/String", ns,
                                  m.string(json.dumps(envelope_json(e),
                                                      separators=(",", ":")))))
        text = log_line(e)
        if text is not None:
            out.append(RosMessage("/rosout", "rcl_interfaces/msg/Log", ns,
                                  m.log(ns, text[0], e.source, text[1])))
        if isinstance(b, SlamMapDelta):
            layer = self.grids.fold(ns, b)
            if layer is not None:
                out.append(self._grid(b.layer, layer))
        elif isinstance(b, SlamScan):
            out += self.scan(ns, b)
        elif isinstance(b, SlamPose):
            out.append(RosMessage("/slam/robot/pose",
                                  "geometry_msgs/msg/PoseWithCovarianceStamped", ns,
                                  m.pose_with_covariance(ns, b.pose, b.covariance)))
            if len(b.particles):
                out.append(RosMessage("/particlecloud", "geometry_msgs/msg/PoseArray", ns,
                                      m.pose_array(ns, b.particles)))
            at = self.odom.estimated(b.scan)  # again after a correction or an approval
            if at is not None:
                out.append(RosMessage("/tf", "tf2_msgs/msg/TFMessage", ns, m.transforms(
                    ns, [(MAP, ODOM, map_to_odom(b.pose, at))])))
        elif isinstance(b, SlamTruth):
            out += [RosMessage("/slam/truth/pose", "geometry_msgs/msg/PoseStamped", ns,
                               m.pose_stamped(ns, b.robot)),
                    RosMessage("/slam/headset/pose", "geometry_msgs/msg/PoseStamped", ns,
                               m.pose_stamped(ns, b.headset))]
        elif isinstance(b, SlamTrajectory):
            out.append(RosMessage("/slam/robot/path", "nav_msgs/msg/Path", ns,
                                  m.path(ns, b.poses)))
        out.extend(RosMessage(v.topic, "sensor_msgs/msg/CompressedImage", v.stamp_ns,
                              m.compressed_image(v.stamp_ns, v.frame, v.jpeg))
                   for v in self.views.project(e))
        return out

    def static(self, ns: int = 0) -> RosMessage:
        """The bag's first message: `base_link` -> `laser`, the identity, at `ns` (a
        session's simulated time starts at 0; a laser log's at its first scan). Its
        header stamp is 0, a static transform's "always"."""
        return RosMessage("/tf_static", "tf2_msgs/msg/TFMessage", ns,
                          self.messages.transforms(0, [(BASE, LASER, (0.0, 0.0, 0.0))]))

    def finish(self) -> list[RosMessage]:
        """The last state of every grid with changes not sent yet."""
        return [self._grid(name, layer) for name, layer in self.grids.finish()]

    def _grid(self, name: str, layer: GridLayer) -> RosMessage:
        topic = MAP_TOPICS.get(name, f"/slam/{name}/map")
        return RosMessage(topic, "nav_msgs/msg/OccupancyGrid", layer.stamp_ns,
                          self.messages.occupancy_grid(layer))


def project(events: Iterable[Envelope], store: Any, grid_every_ns: int = 1_000_000_000
            ) -> Iterator[RosMessage]:
    """Every message of the bag of `events` (in recorded order), the grids not yet sent
    last."""
    fold = Ros2Projection(Messages(store.types), grid_every_ns)
    yield fold.static()
    for e in events:
        yield from fold.project(e)
    yield from fold.finish()


# ------------------------------------------------------------------ the bag


def _qos(latched: bool) -> Any:
    """The QoS a recorder would have seen offered: reliable, keep last; transient local
    for the latched topics, so that `ros2 bag play` serves them to late subscribers."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    never = QosTime(sec=2147483647, nsec=4294967295)
    return Qos(QosHistory.KEEP_LAST, 1 if latched else 10, QosReliability.RELIABLE,
               QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
               never, never, QosLiveliness.AUTOMATIC, never, False)


def export(events: Iterable[Envelope], out: str | Path,
           metadata: Iterable[tuple[str, dict[str, str]]] = (),
           grid_every_ns: int = 1_000_000_000) -> dict[str, int]:
    """Write the bag of `events` as the rosbag2 directory `out` (which must not exist);
    the recording's metadata records go into the bag's `custom_data` as JSON, one key
    per record, its name (`jisa.session`). Returns how many messages each topic holds."""
    store = typestore()
    return write_bag(project(events, store, grid_every_ns), store, out, metadata)


def write_bag(messages: Iterable[RosMessage], store: Any, out: str | Path,
              metadata: Iterable[tuple[str, dict[str, Any]]] = ()) -> dict[str, int]:
    """Write `messages` (of `store`'s types, in time order) as the rosbag2 directory
    `out` (which must not exist), `metadata` as its `custom_data`; nothing is left of
    it on a failure. Returns how many messages each topic holds."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    counts: dict[str, int] = {}
    writer = Writer(Path(out), version=8, storage_plugin=StoragePlugin.MCAP)
    # zstd chunks inside the MCAP file, as `ros2 bag record`'s zstd storage presets write:
    # the bag stays one indexed file that rosbag2, Foxglove and `jisa slam run` read as is
    # (the grids make an uncompressed bag about ten times the recording).
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()  # creates the directory `out` (WriterError when it exists: not ours)
    try:
        for name, record in metadata:
            writer.set_custom_data(name, json.dumps(record, sort_keys=True))
        connections: dict[str, Any] = {}
        for rm in messages:
            conn = connections.get(rm.topic)
            if conn is None:
                conn = connections[rm.topic] = writer.add_connection(
                    rm.topic, rm.msgtype, typestore=store,
                    offered_qos_profiles=[_qos(rm.topic in LATCHED)])
            writer.write(conn, rm.stamp_ns, store.serialize_cdr(rm.msg, rm.msgtype))
            counts[rm.topic] = counts.get(rm.topic, 0) + 1
        writer.close()
    except BaseException:  # a full disk, Ctrl-C: no half-written bag is left
        writer.abort()
        shutil.rmtree(out, ignore_errors=True)
        raise
    return counts
