"""`jisa export`: a recording rewritten for another tool. `--foxglove`: an MCAP file
Foxglove decodes and draws (JSON messages, Foxglove's schemas for the maps, poses, log
and images: `viewer/foxglove.py`). `--ros2`: a rosbag2 directory of ROS 2 messages
(scans, odometry, tf, occupancy grids, poses, the log: `viewer/ros2.py`) for `ros2 bag
play`, rviz2 and nav2; `--ros1`: the same messages in a ROS 1 bag file
(`viewer/ros1.py`) for `rosbag play`, rviz and slam_gmapping. The recording is read as
`replay`, `inspect` and `view` read it: a damaged one is refused unless
`--allow-damaged`. A CARMEN laser log (plain or .gz) in place of the recording exports,
with `--ros2` or `--ros1`, to the bag of its scans, odometry and reference trajectory
(`viewer/ros2_log.py`), for a ROS SLAM node to run on."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from coordinator.cli.common import fail, output_file, recording_file
from coordinator.cli.recording import AllowDamaged, read_checked

FORMATS = ("--foxglove", "--ros2", "--ros1")


def export(
    recording: Annotated[Path, typer.Argument(
        help="A session.mcap; with --ros2 or --ros1 also a CARMEN laser log (plain or "
             ".gz).")],
    out: Annotated[Path | None, typer.Option(
        "-o", "--out", help="With --foxglove the MCAP file to write; with --ros2 the bag "
        "directory to create, with --ros1 the .bag file (neither may exist).")] = None,
    foxglove: Annotated[bool, typer.Option(
        "--foxglove", help="For Foxglove: JSON messages with Foxglove's schemas (Grid, "
        "PoseInFrame, Log, CompressedImage) and every other event as JSON.")] = False,
    ros2: Annotated[bool, typer.Option(
        "--ros2", help="For ROS 2: a rosbag2 directory (MCAP storage) with /scan, /odom, "
        "/tf, /map (OccupancyGrid), the poses, /rosout and every other event as JSON on "
        "/jisa/events; `jisa slam run DIR` reads it back.")] = False,
    ros1: Annotated[bool, typer.Option(
        "--ros1", help="For ROS 1 (Noetic): the messages of --ros2 in a ROS 1 .bag file; "
        "`jisa slam run FILE.bag` reads it back.")] = False,
    grid_every: Annotated[float | None, typer.Option(
        "--grid-every", metavar="SECONDS", help="Between keyframes, send a map's grid at "
        "most once every SECONDS of simulated time (0: at every delta; default 1).")
    ] = None,
    allow_damaged: AllowDamaged = False,
    noise_seed: Annotated[int | None, typer.Option(
        min=0, help="A corrected laser log's synthesised odometry: its seed, as `jisa slam "
        "run LOG --noise-seed` (default 0).")] = None,
    log_kind: Annotated[str, typer.Option(
        help="A laser log's kind: auto | corrected | raw, as `jisa slam run "
        "--log-kind`.")] = "auto",
) -> None:
    """Export a recording for another tool (a laser log too, as a ROS bag). `--foxglove`
    writes an MCAP file that Foxglove opens with its panels drawing the maps, poses, log
    and puzzle images; its timeline is simulated time. `--ros2` writes a ROS 2 bag of the
    SLAM side (scans, odometry, tf tree map -> odom -> base_link, the maps as
    OccupancyGrid, the estimate, truth and result), the log and every event, stamped in
    simulated time; `--ros1` the same as a ROS 1 bag. A CARMEN log becomes the bag of its
    scans, odometry and reference trajectory, at its own times."""
    chosen = [flag for flag, on in zip(FORMATS, (foxglove, ros2, ros1), strict=True) if on]
    if len(chosen) != 1:
        raise fail("say which format: --foxglove, --ros2 or --ros1" if not chosen
                   else f"give one format, not {' and '.join(chosen)}")
    fmt = chosen[0]
    if out is None:
        raise fail({"--foxglove": "give -o OUT.mcap", "--ros2": "give -o DIR (the bag "
                    "directory)", "--ros1": "give -o OUT.bag"}[fmt])
    if fmt == "--foxglove" and out.suffix != ".mcap":
        raise fail("the output file must end in .mcap")
    if fmt == "--ros1" and out.suffix != ".bag":
        raise fail("the output file must end in .bag")
    if fmt != "--foxglove" and (out.exists() or out.is_symlink()):
        raise fail(f"-o {out} exists; a bag is written new: remove it or give another"
                   + (" (a directory)" if fmt == "--ros2" else ""))
    if grid_every is not None and grid_every < 0:
        raise fail(f"--grid-every must be 0 or more seconds, not {grid_every}")
    if recording.suffix != ".mcap":
        if fmt == "--foxglove":
            raise fail(f"{recording}: a laser log exports with --ros2 or --ros1 (--foxglove "
                       "takes a session.mcap)")
        given = [flag for flag, on in (("--grid-every", grid_every is not None),
                                        ("--allow-damaged", allow_damaged)) if on]
        if given:
            raise fail(f"{', '.join(given)}: for a session.mcap, not for a laser log")
        output_file(out, "-o")
        _export_log(recording, out, noise_seed, log_kind, fmt)
        return
    given = [flag for flag, on in (("--log-kind", log_kind != "auto"),
                                    ("--noise-seed", noise_seed is not None)) if on]
    if given:
        raise fail(f"{', '.join(given)}: for a laser log, not for a session.mcap")
    every_ns = round((1.0 if grid_every is None else grid_every) * 1e9)
    recording_file(recording, note_truncation=False)
    if out.exists() and out.resolve() == recording.resolve():
        raise fail(f"-o {out} is the recording itself; give another file")
    output_file(out, "-o")
    rec = read_checked(recording, allow_damaged)
    metadata = [(md.name, dict(md.metadata)) for md in rec.raw.metadata]
    t = time.perf_counter()
    try:
        if fmt == "--foxglove":
            from viewer.foxglove import export as export_foxglove

            n = export_foxglove(rec.envelopes, out, metadata, every_ns)
            what = f"{n} Foxglove messages"
        elif fmt == "--ros2":
            from viewer.ros2 import export as export_ros2

            counts = export_ros2(rec.envelopes, out, metadata, every_ns)
            what = _bag_of(counts, "ROS 2")
        else:
            from viewer.ros1 import export as export_ros1

            counts = export_ros1(rec.envelopes, out, every_ns)
            what = _bag_of(counts, "ROS 1")
    except (KeyboardInterrupt, Exception) as exc:
        if fmt == "--foxglove":  # a bag removes itself
            _discard(out)
        _failed(exc, out)
        raise
    typer.echo(f"{len(rec.events)} events exported to {out} as {what} in "
               f"{time.perf_counter() - t:.1f} s")


def _bag_of(counts: dict[str, int], ros: str) -> str:
    return f"a {ros} bag of {sum(counts.values())} messages on {len(counts)} topics"


def _failed(exc: BaseException, out: Path) -> None:
    """An export that failed while writing: one line (Ctrl-C, a full disk, rosbags'
    refusal, e.g. -o appeared since the check); anything else goes on up."""
    from rosbags.rosbag1 import WriterError as WriterError1
    from rosbags.rosbag2 import WriterError

    if isinstance(exc, KeyboardInterrupt):
        raise fail(f"interrupted: {out} not written", code=130) from None
    if isinstance(exc, OSError):
        raise fail(f"cannot write {out}: {exc.strerror or exc}", code=1) from None
    if isinstance(exc, WriterError | WriterError1):
        raise fail(f"cannot write {out}: {' '.join(str(exc).split())}", code=1) from None


def _export_log(log: Path, out: Path, noise_seed: int | None, log_kind: str,
                fmt: str) -> None:
    """`jisa export LOG --ros2|--ros1 -o OUT`: the laser log's bag."""
    from agents.sim.carmen import CarmenFormatError, read_carmen

    kinds = {"auto": None, "corrected": True, "raw": False}
    if log_kind not in kinds:
        raise fail(f"--log-kind must be auto, corrected or raw, not {log_kind!r}")
    if not log.is_file():
        raise fail(f"no such log file: {log}" if not log.exists() else
                   f"{log} is not a file: give a CARMEN log, or a session.mcap")
    t = time.perf_counter()
    seed = 0 if noise_seed is None else noise_seed
    try:
        read = read_carmen(log, noise_seed=seed, corrected=kinds[log_kind])
    except (CarmenFormatError, ValueError, EOFError, OSError) as exc:  # a gzip error too
        text = getattr(exc, "strerror", None) or str(exc)
        raise fail(text if log.name in text else f"{log}: {text}") from None
    if noise_seed is not None and not read.corrected:
        raise fail(f"--noise-seed: {log} is a raw log, whose odometry is as logged")
    about = {"source": log.name, "corrected": read.corrected,
             "noise_seed": seed if read.corrected else None,  # a raw log's is as logged
             "scans": len(read.scans), "beams": read.beams}
    try:
        if fmt == "--ros2":
            from viewer.ros2_log import export_log

            counts = export_log(read, out, about)
        else:
            from viewer.ros1 import export_log as export_log1

            counts = export_log1(read, out)
    except ValueError as exc:  # a log the bag cannot hold: nothing written
        raise fail(f"{log}: {exc}") from None
    except (KeyboardInterrupt, Exception) as exc:
        _failed(exc, out)
        raise
    odometry = ("synthesised from its trajectory, noise seed "
                f"{seed}" if read.corrected else "as logged")
    typer.echo(f"{len(read.scans)} scans of {log.name} exported to {out} as "
               f"{_bag_of(counts, 'ROS 2' if fmt == '--ros2' else 'ROS 1')} in "
               f"{time.perf_counter() - t:.1f} s (odometry {odometry}"
               + ("; the reference trajectory on /slam/truth/pose)"
                  if read.ground_truth is not None else ")"))


def _discard(out: Path) -> None:
    """A half-written export file goes; a device written to (/dev/null) stays."""
    if out.is_file() and not out.is_symlink():
        out.unlink()
