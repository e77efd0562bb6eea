"""A ROS 1 bag that ROS 1 itself wrote (its own rosbag and message classes, as a robot's
ROS 1 install records) plays as the same recording written with rosbags: the same scans,
odometry and truth to the bit, the same run; with its chunks compressed (bz2, lz4) too.

ROS 1's Python packages are Debian's (python3-rosbag and the message packages), for the
system Python, not the project's environment: the bag is written in a subprocess of that
Python (``ros1_reference.py``). `.ci/run` installs them."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from agents.sim.carmen import CarmenLog, read_carmen
from agents.sim.rosbag import RosbagLog, read_rosbag
from coordinator.session import slam_experiment as experiment
from tests.ros_messages import assert_same_fields, read_topics
from tests.slam.conftest import shared_freiburg
from tests.slam.test_rosbag import PARTICLES, bag_of_log

REFERENCE = Path(__file__).with_name("ros1_reference.py")
#: Scans of the shared log in these bags: enough for resamplings and a closed room.
SCANS = 120


@pytest.fixture(scope="module")
def log() -> CarmenLog:
    # the odometry `jisa slam run LOG` synthesises, as in test_rosbag
    full = read_carmen(shared_freiburg(), noise_seed=0)
    assert full.ground_truth is not None
    return CarmenLog(full.scans[:SCANS], [], full.ground_truth[:SCANS], full.corrected,
                     full.beams)


def reference_bag(log: CarmenLog, path: Path, python: str, compression: str) -> Path:
    """The log as ROS 1 records it: /scan, /odom, /truth and a zero laser offset on
    /tf_static, the topics and stamps of `bag_of_log`."""
    assert log.ground_truth is not None
    f32 = np.float32
    scans = []
    for s in log.scans:
        a0, inc = float(s.angles[0]), float(s.angles[1] - s.angles[0])
        # LaserScan's angles are float32: angle_max as `scan_msg` computes it
        a_max = float(f32(a0 + (len(s.ranges) - 1) * inc))
        scans.append([s.stamp_ns, a0, a_max, inc, *map(float, s.ranges)])
    rec = {"laser": [0.0, 0.0, 0.0, 0.0], "scans": scans,
           "odom": [[s.stamp_ns, *map(float, s.odom)] for s in log.scans],
           "truth": [[s.stamp_ns, *map(float, gt)]
                     for s, gt in zip(log.scans, log.ground_truth, strict=True)]}
    done = subprocess.run([python, str(REFERENCE), str(path), compression],
                          input=json.dumps(rec), text=True, capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return path


def same_recording(a: RosbagLog, b: RosbagLog) -> None:
    assert (a.format, a.offset_source, a.notes) == (b.format, b.offset_source, b.notes)
    assert np.array_equal(a.laser_offset, b.laser_offset)
    assert len(a.log.scans) == len(b.log.scans) == SCANS
    for x, y in zip(a.log.scans, b.log.scans, strict=True):
        assert x.stamp_ns == y.stamp_ns
        assert np.array_equal(x.ranges, y.ranges, equal_nan=True)
        assert np.array_equal(x.angles, y.angles) and np.array_equal(x.odom, y.odom)
    assert a.log.ground_truth is not None and b.log.ground_truth is not None
    assert np.array_equal(a.log.ground_truth, b.log.ground_truth)


@pytest.mark.parametrize("compression", ["none", "bz2", "lz4"])
def test_a_bag_ros1_wrote_reads_as_the_bag_rosbags_wrote(
        log: CarmenLog, ros1_python: str, tmp_path: Path, compression: str) -> None:
    ref = reference_bag(log, tmp_path / "ros1.bag", ros1_python, compression)
    data = ref.read_bytes()
    assert data.startswith(b"#ROSBAG V2.0\n")
    assert f"compression={compression}".encode() in data  # in every chunk's header
    ours = bag_of_log(log, tmp_path / "rosbags.bag", ros1=True)
    theirs, mine = read_rosbag(ref, truth_topic="/truth"), read_rosbag(ours, truth_topic="/truth")
    assert theirs.format == "rosbag1" and theirs.offset_source == "/tf_static"
    assert theirs.notes == []
    same_recording(theirs, mine)
    # and every message, every field (angle_max too, which the player does not read)
    # (ROS 1's rosbag numbers the headers' seq, the rosbags-written bag leaves 0)
    ref_msgs, our_msgs = read_topics(ref), read_topics(ours)
    assert {t: [n for _, n, _ in r] for t, r in ref_msgs.items()} == {
        t: [n for _, n, _ in r] for t, r in our_msgs.items()}
    for topic, rows in ref_msgs.items():
        for (_, ns, x), (_, _, y) in zip(rows, our_msgs[topic], strict=True):
            assert_same_fields(x, y, f"{topic}@{ns}", skip=("seq",))


def test_the_bag_ros1_wrote_gives_the_same_run(log: CarmenLog, ros1_python: str,
                                               tmp_path: Path) -> None:
    ref = reference_bag(log, tmp_path / "ros1.bag", ros1_python, "lz4")
    ours = bag_of_log(log, tmp_path / "rosbags.bag", ros1=True)
    runs = [experiment.run_rosbag(experiment.read_bag(p, truth_topic="/truth"), p.name,
                                  PARTICLES, seed=3) for p in (ref, ours)]
    assert runs[0].figures["digest"] == runs[1].figures["digest"]
    assert np.array_equal(runs[0].estimate, runs[1].estimate)
    assert runs[0].figures["ate_rmse_m"] == runs[1].figures["ate_rmse_m"] < 0.1
    assert runs[0].figures["scans"] == SCANS
