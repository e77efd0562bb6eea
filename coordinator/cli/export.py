"""`jisa export`: a recording rewritten for another tool. `--foxglove`: an MCAP file
Foxglove decodes and draws (JSON messages, Foxglove's schemas for the maps, poses, log
and images: `viewer/foxglove.py`). `--ros2`: a rosbag2 directory of ROS 2 messages
(scans, odometry, tf, occupancy grids, poses, the log: `viewer/ros2.py`) for `ros2 bag
play`, rviz2 and nav2. The recording is read as `replay`, `inspect` and `view` read it: a
damaged one is refused unless `--allow-damaged`."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from coordinator.cli.common import fail, output_file, recording_file
from coordinator.cli.recording import AllowDamaged, read_checked


def export(
    recording: Annotated[Path, typer.Argument(help="A session.mcap.")],
    out: Annotated[Path | None, typer.Option(
        "-o", "--out", help="With --foxglove the MCAP file to write; with --ros2 the bag "
        "directory to create (it must not exist).")] = None,
    foxglove: Annotated[bool, typer.Option(
        "--foxglove", help="For Foxglove: JSON messages with Foxglove's schemas (Grid, "
        "PoseInFrame, Log, CompressedImage) and every other event as JSON.")] = False,
    ros2: Annotated[bool, typer.Option(
        "--ros2", help="For ROS 2: a rosbag2 directory (MCAP storage) with /scan, /odom, "
        "/tf, /map (OccupancyGrid), the poses, /rosout and every other event as JSON on "
        "/jisa/events; `jisa slam run DIR` reads it back.")] = False,
    grid_every: Annotated[float, typer.Option(
        "--grid-every", metavar="SECONDS", help="Between keyframes, send a map's grid at "
        "most once every SECONDS of simulated time (0: at every delta).")] = 1.0,
    allow_damaged: AllowDamaged = False,
) -> None:
    """Export a recording for another viewer. `--foxglove` writes an MCAP file that
    Foxglove opens with its panels drawing the maps, poses, log and puzzle images; its
    timeline is simulated time. `--ros2` writes a ROS 2 bag of the SLAM side (scans,
    odometry, tf tree map -> odom -> base_link, the maps as OccupancyGrid, the estimate,
    truth and result), the log and every event, stamped in simulated time."""
    if foxglove == ros2:
        raise fail("say which format: --foxglove or --ros2" if not foxglove
                   else "give one format: --foxglove or --ros2, not both")
    if out is None:
        raise fail("give -o OUT.mcap" if foxglove else "give -o DIR (the bag directory)")
    if foxglove and out.suffix != ".mcap":
        raise fail("the output file must end in .mcap")
    if ros2 and (out.exists() or out.is_symlink()):
        raise fail(f"-o {out} exists; a bag is written into a new directory: remove it "
                   "or give another")
    if grid_every < 0:
        raise fail(f"--grid-every must be 0 or more seconds, not {grid_every}")
    recording_file(recording, note_truncation=False)
    if out.exists() and out.resolve() == recording.resolve():
        raise fail(f"-o {out} is the recording itself; give another file")
    output_file(out, "-o")
    rec = read_checked(recording, allow_damaged)
    metadata = [(md.name, dict(md.metadata)) for md in rec.raw.metadata]
    t = time.perf_counter()
    try:
        if foxglove:
            from viewer.foxglove import export as export_foxglove

            n = export_foxglove(rec.envelopes, out, metadata, round(grid_every * 1e9))
            what = f"{n} Foxglove messages"
        else:
            from viewer.ros2 import export as export_ros2

            counts = export_ros2(rec.envelopes, out, metadata, round(grid_every * 1e9))
            what = (f"a ROS 2 bag of {sum(counts.values())} messages on {len(counts)} "
                    "topics")
    except (KeyboardInterrupt, Exception) as exc:
        if foxglove:  # a bag removes itself
            _discard(out)
        if isinstance(exc, KeyboardInterrupt):
            raise fail(f"interrupted: {out} not written", code=130) from None
        if isinstance(exc, OSError):
            raise fail(f"cannot write {out}: {exc.strerror or exc}", code=1) from None
        from rosbags.rosbag2 import WriterError

        if isinstance(exc, WriterError):  # rosbags' refusal, e.g. -o appeared since
            raise fail(f"cannot write {out}: {' '.join(str(exc).split())}", code=1) from None
        raise
    typer.echo(f"{len(rec.events)} events exported to {out} as {what} in "
               f"{time.perf_counter() - t:.1f} s")


def _discard(out: Path) -> None:
    """A half-written export file goes; a device written to (/dev/null) stays."""
    if out.is_file() and not out.is_symlink():
        out.unlink()
