"""`jisa export LOG --ros2 -o DIR`: a CARMEN laser log as a ROS 2 bag. `jisa slam run`
on the bag is the run of the log as the messages hold it (float32 ranges, quaternion
headings), to the bit; a raw log keeps its odometry; bad input is one line, no bag."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer
from rosbags.rosbag2 import Reader
from ruamel.yaml import YAML
from typer.testing import CliRunner

from agents.sim.carmen import CarmenLog, read_carmen
from agents.sim.rosbag import quaternion_of_yaw, read_rosbag, yaw_of_quaternion
from coordinator.cli.export import export
from coordinator.session import slam_experiment as experiment
from tests.jisa_slam.test_log_session import sim_log
from tests.slam.conftest import shared_freiburg
from tests.slam.test_rosbag import PARTICLES, as_ros_messages_hold_it
from viewer.ros2_log import TRUTH_TOPIC

app = typer.Typer()
app.command()(export)


def _run(*args: str) -> Any:
    return CliRunner().invoke(app, list(args))


@pytest.fixture(scope="module")
def freiburg_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("log-bag") / "freiburg"
    res = _run(str(shared_freiburg()), "--ros2", "-o", str(out), "--noise-seed", "1")
    assert res.exit_code == 0, res.output
    assert res.output.startswith("292 scans of freiburg-101-corrected.log.gz exported to")
    assert "noise seed 1; the reference trajectory on /slam/truth/pose" in res.output
    return out


def test_the_bag_of_a_log_runs_as_the_log(freiburg_bag: Path) -> None:
    log = read_carmen(shared_freiburg(), noise_seed=1)
    bag = read_rosbag(freiburg_bag, truth_topic=TRUTH_TOPIC)
    assert (bag.format, bag.offset_source, bag.notes) == ("rosbag2", "/tf_static", [])
    held = as_ros_messages_hold_it(log)
    assert len(bag.log.scans) == len(log.scans) == 292
    for a, b in zip(bag.log.scans, held.scans, strict=True):
        assert a.stamp_ns == b.stamp_ns  # the log's own times
        assert np.array_equal(a.ranges, b.ranges, equal_nan=True)
        assert np.array_equal(a.angles, b.angles) and np.array_equal(a.odom, b.odom)
    assert np.array_equal(bag.log.ground_truth, held.ground_truth)  # type: ignore[arg-type]
    from_bag = experiment.run_rosbag(bag, freiburg_bag.name, PARTICLES, seed=2)
    from_log = experiment.run_carmen(held, "freiburg", PARTICLES, seed=2, noise_seed=1)
    assert from_bag.figures["digest"] == from_log.figures["digest"]
    assert from_bag.figures["ate_rmse_m"] == from_log.figures["ate_rmse_m"] < 0.1
    with Reader(freiburg_bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        # the bag starts with the log's first scan (`ros2 bag play` does not wait for it)
        assert reader.start_time == log.scans[0].stamp_ns
        assert reader.end_time == log.scans[-1].stamp_ns + 1
    info = YAML(typ="safe").load((freiburg_bag / "metadata.yaml").read_text())
    custom = info["rosbag2_bagfile_information"]["custom_data"]
    assert json.loads(custom["jisa.log"]) == {
        "source": "freiburg-101-corrected.log.gz", "corrected": True, "noise_seed": 1,
        "scans": 292, "beams": 360}
    assert counts == {"/tf_static": 1, "/scan": 292, "/odom": 292, "/tf": 292,
                      TRUTH_TOPIC: 292}


def held_odometry(log: CarmenLog) -> list[np.ndarray]:
    """Each scan's odometry as an Odometry message holds it (the heading through a
    quaternion)."""
    return [np.array([s.odom[0], s.odom[1],
                      yaw_of_quaternion(*quaternion_of_yaw(float(s.odom[2])))])
            for s in log.scans]


def test_a_raw_log_keeps_its_odometry_and_has_no_truth(tmp_path: Path) -> None:
    raw = sim_log(tmp_path / "loop-raw.log.gz", 60, corrected=False)
    log = read_carmen(raw)
    assert not log.corrected and log.ground_truth is None
    res = _run(str(raw), "--ros2", "-o", str(tmp_path / "bag"))
    assert res.exit_code == 0, res.output
    assert "(odometry as logged)" in res.output
    bag = read_rosbag(tmp_path / "bag")
    assert bag.log.ground_truth is None and len(bag.log.scans) == len(log.scans)
    for a, b in zip(bag.log.scans, held_odometry(log), strict=True):
        assert np.array_equal(a.odom, b)
    with Reader(tmp_path / "bag") as reader:
        assert TRUTH_TOPIC not in {c.topic for c in reader.connections}
    info = YAML(typ="safe").load((tmp_path / "bag" / "metadata.yaml").read_text())
    about = json.loads(info["rosbag2_bagfile_information"]["custom_data"]["jisa.log"])
    assert about["corrected"] is False and about["noise_seed"] is None
    res = _run(str(raw), "--ros2", "-o", str(tmp_path / "again"), "--noise-seed", "3")
    assert res.exit_code == 2 and "is a raw log, whose odometry is as logged" in res.output
    assert not (tmp_path / "again").exists()


@pytest.mark.parametrize(("args", "message"), [
    (["--foxglove", "-o", "x.mcap"], "a laser log exports with --ros2"),
    (["--ros2", "-o", "bag", "--log-kind", "mixed"], "--log-kind must be auto, corrected"),
    (["--ros2", "-o", "bag", "--grid-every", "2"], "--grid-every: for a session.mcap"),
    (["--ros2", "-o", "bag", "--allow-damaged"], "--allow-damaged: for a session.mcap"),
    (["--ros2", "-o", "no/such/bag"], "no/such"),
])
def test_bad_options_for_a_log_are_one_line(tmp_path: Path, args: list[str],
                                            message: str) -> None:
    log = sim_log(tmp_path / "l.log.gz", 20)
    res = _run(str(log), *[str(tmp_path / a) if a in ("x.mcap", "bag", "no/such/bag") else a
                           for a in args])
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1 and message in lines[0], res.output
    assert not (tmp_path / "bag").exists() and not (tmp_path / "no").exists()


def test_a_file_that_is_no_log_is_one_line_and_leaves_no_bag(tmp_path: Path) -> None:
    junk = tmp_path / "notes.txt"
    junk.write_text("nothing a laser wrote\n")
    gz = tmp_path / "broken.log.gz"
    gz.write_bytes(b"not gzip at all")
    for path in (junk, gz, tmp_path / "missing.log"):
        res = _run(str(path), "--ros2", "-o", str(tmp_path / "bag"))
        lines = res.output.strip().splitlines()
        assert res.exit_code == 2 and len(lines) == 1, res.output
        assert path.name in lines[0]
        assert not (tmp_path / "bag").exists()
    for extra in (["--log-kind", "raw"], ["--noise-seed", "1"]):
        res = _run(str(tmp_path / "x.mcap"), "--ros2", "-o", str(tmp_path / "bag"), *extra)
        assert res.exit_code == 2, res.output
        assert f"{extra[0]}: for a laser log, not for a session.mcap" in res.output


def test_a_full_disk_is_one_line_and_leaves_no_bag(small_disk: Path) -> None:
    (small_disk / "filler").write_bytes(bytes(330 * 1024))  # the bag takes about 240 KiB
    out = small_disk / "bag"
    res = _run(str(shared_freiburg()), "--ros2", "-o", str(out))
    lines = res.output.strip().splitlines()
    assert res.exit_code == 1 and len(lines) == 1, res.output
    assert "No space left on device" in lines[0]
    assert not out.exists()
