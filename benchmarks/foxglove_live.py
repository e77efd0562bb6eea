"""What serving a session to Foxglove live costs, beside writing the export file: the
events of each recording projected (`viewer.foxglove.FoxgloveProjection`) and handed to
the WebSocket server of `jisa view --live --foxglove` with one client subscribed to
every channel (the client of the tests, on a thread of this process), against the same
projection written to an MCAP file in memory. No bus: the figures are the viewer's own
work per event, which a live session must stay under.

    python benchmarks/foxglove_live.py                       # the golden puzzle session
    python benchmarks/foxglove_live.py runs/S/session.mcap --json out.json
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the tests package

from recorder.reader import read_recording
from tests.viewer.foxglove_client import FoxgloveClient
from viewer.foxglove import FoxgloveProjection, project, write
from viewer.foxglove_live import FoxgloveServer

GOLDEN = Path(__file__).resolve().parent.parent / "tests" / "golden" / "puzzle-session.mcap"


def measure(path: Path) -> dict[str, Any]:
    envelopes = read_recording(path).envelopes
    t = time.perf_counter()
    n = write(project(envelopes), io.BytesIO())
    file_s = time.perf_counter() - t

    server = FoxgloveServer(port=0).start()
    try:
        for m in project(envelopes):  # a first pass advertises every channel
            server.send(m)
        client = FoxgloveClient(int(server.url.rpartition(":")[2]), connect_s=10.0).start()
        if not client.wait(lambda got: bool(got.channels) and all(
                server.watched(c["topic"]) for c in got.channels.values()), 20.0):
            raise SystemExit("the client did not subscribe to every channel")
        before = len(client.got.messages)
        fold, sent = FoxgloveProjection(), 0
        t = time.perf_counter()
        for e in envelopes:  # the timed pass: what `serve_live` does per event
            server.tick(e.stamp_ns)
            for m in fold.project(e):
                server.send(m)
                sent += 1
        for m in fold.finish():
            server.send(m)
            sent += 1
        live_s = time.perf_counter() - t
        client.wait(lambda got: len(got.messages) - before >= sent, 30.0)
        received = len(client.stop().messages) - before
    finally:
        server.stop()
    return {"recording": str(path), "events": len(envelopes), "messages": n,
            "file_s": file_s, "live_s": live_s, "received": received, "sent": sent}


def main(paths: list[Path], json_out: Path | None) -> None:
    rows = [measure(p) for p in paths]
    print(f"{'recording':40} {'events':>7} {'messages':>8} {'file ev/s':>10} "
          f"{'live ev/s':>10} {'received':>9}")
    for r in rows:
        print(f"{Path(r['recording']).name[:40]:40} {r['events']:7d} {r['messages']:8d} "
              f"{r['events'] / r['file_s']:10.0f} {r['events'] / r['live_s']:10.0f} "
              f"{r['received']:4d}/{r['sent']:<4d}")
    if json_out is not None:
        json_out.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recordings", nargs="*", type=Path, default=[GOLDEN])
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = ap.parse_args()
    main(args.recordings, args.json)
