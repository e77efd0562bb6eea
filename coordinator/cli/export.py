"""`jisa export`: a recording rewritten for another tool. `--foxglove`: an MCAP file
Foxglove decodes and draws (JSON messages, Foxglove's schemas for the maps, poses, log
and images: `viewer/foxglove.py`). `--ros2`: a rosbag2 directory of ROS 2 messages
(scans, odometry, tf, occupancy grids, poses, the log: `viewer/ros2.py`) for `ros2 bag
play`, rviz2 and nav2. The recording is read as `replay`, `inspect` and `view` read it: a
damaged one is refused unless `--allow-damaged`. A CARMEN laser log (plain or .gz) in
place of the recording exports, with `--ros2`, to the bag of its scans, odometry and
reference trajectory (`viewer/ros2_log.py`), for a ROS 2 SLAM node to run on."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from coordinator.cli.common import fail, output_file, recording_file
from coordinator.cli.recording import AllowDamaged, read_checked


def export(
    recording: Annotated[Path, typer.Argument(
        help="A session.mcap; with --ros2 also a CARMEN laser log (plain or .gz).")],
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
    if grid_every is not None and grid_every < 0:
        raise fail(f"--grid-every must be 0 or more seconds, not {grid_every}")
    if recording.suffix != ".mcap":
        if foxglove:
            raise fail(f"{recording}: a laser log exports with --ros2 (--foxglove takes a "
                       "session.mcap)")
        given = [flag for flag, on in (("--grid-every", grid_every is not None),
                                        ("--allow-damaged", allow_damaged)) if on]
        if given:
            raise fail(f"{', '.join(given)}: for a session.mcap, not for a laser log")
        output_file(out, "-o")
        _export_log(recording, out, noise_seed, log_kind)
        return
    given = [flag for flag, on in (("--log-kind", log_kind != "auto"),
                                    ("--noise-seed", noise_seed is not None)) if on]
    if given:
        raise fail(f"{', '.join(given)}: for a laser log, not for a session.mcap")
    grid_every = 1.0 if grid_every is None else grid_every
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


def _export_log(log: Path, out: Path, noise_seed: int | None, log_kind: str) -> None:
    """`jisa export LOG --ros2 -o DIR`: the laser log's bag."""
    from rosbags.rosbag2 import WriterError

    from agents.sim.carmen import CarmenFormatError, read_carmen
    from viewer.ros2_log import export_log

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
        counts = export_log(read, out, about)
    except KeyboardInterrupt:
        raise fail(f"interrupted: {out} not written", code=130) from None
    except ValueError as exc:  # a log the bag cannot hold: nothing written
        raise fail(f"{log}: {exc}") from None
    except OSError as exc:  # a full disk: the bag removed itself
        raise fail(f"cannot write {out}: {exc.strerror or exc}", code=1) from None
    except WriterError as exc:  # rosbags' refusal, e.g. -o appeared since the check
        raise fail(f"cannot write {out}: {' '.join(str(exc).split())}", code=1) from None
    odometry = ("synthesised from its trajectory, noise seed "
                f"{seed}" if read.corrected else "as logged")
    typer.echo(f"{len(read.scans)} scans of {log.name} exported to {out} as a ROS 2 bag of "
               f"{sum(counts.values())} messages on {len(counts)} topics in "
               f"{time.perf_counter() - t:.1f} s (odometry {odometry}"
               + ("; the reference trajectory on /slam/truth/pose)"
                  if read.ground_truth is not None else ")"))


def _discard(out: Path) -> None:
    """A half-written export file goes; a device written to (/dev/null) stays."""
    if out.is_file() and not out.is_symlink():
        out.unlink()
