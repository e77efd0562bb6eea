"""`jisa export --foxglove`: a recording rewritten as an MCAP file Foxglove decodes and
draws (JSON messages, Foxglove's schemas for the maps, poses, log and images:
`viewer/foxglove.py`). The recording is read as `replay`, `inspect` and `view` read it:
a damaged one is refused unless `--allow-damaged`."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from coordinator.cli.common import fail, output_file, recording_file
from coordinator.cli.recording import AllowDamaged, read_checked


def export(
    recording: Annotated[Path, typer.Argument(help="A session.mcap.")],
    out: Annotated[Path | None, typer.Option("-o", "--out", help="The MCAP file to write.")
                   ] = None,
    foxglove: Annotated[bool, typer.Option(
        "--foxglove", help="For Foxglove: JSON messages with Foxglove's schemas (Grid, "
        "PoseInFrame, Log, CompressedImage) and every other event as JSON.")] = False,
    grid_every: Annotated[float, typer.Option(
        "--grid-every", metavar="SECONDS", help="Between keyframes, send a map's grid at "
        "most once every SECONDS of simulated time (0: at every delta).")] = 1.0,
    allow_damaged: AllowDamaged = False,
) -> None:
    """Export a recording for another viewer. `--foxglove` writes an MCAP file that
    Foxglove opens with its panels drawing the maps, poses, log and puzzle images; its
    timeline is simulated time."""
    if not foxglove:
        raise fail("say which format: --foxglove (the only one so far)")
    if out is None:
        raise fail("give -o OUT.mcap")
    if out.suffix != ".mcap":
        raise fail("the output file must end in .mcap")
    if grid_every < 0:
        raise fail(f"--grid-every must be 0 or more seconds, not {grid_every}")
    recording_file(recording, note_truncation=False)
    if out.exists() and out.resolve() == recording.resolve():
        raise fail(f"-o {out} is the recording itself; give another file")
    output_file(out, "-o")
    from viewer.foxglove import export as export_foxglove

    rec = read_checked(recording, allow_damaged)
    metadata = [(md.name, dict(md.metadata)) for md in rec.raw.metadata]
    t = time.perf_counter()
    try:
        n = export_foxglove(rec.envelopes, out, metadata, round(grid_every * 1e9))
    except OSError as exc:
        out.unlink(missing_ok=True)
        raise fail(f"cannot write {out}: {exc.strerror or exc}", code=1) from None
    typer.echo(f"{len(rec.events)} events exported to {out} as {n} Foxglove messages in "
               f"{time.perf_counter() - t:.1f} s")
