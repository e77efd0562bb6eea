"""`jisa bench bus`: end-to-end throughput and round trip of the event backbone.

P publisher processes each publish N/P `load.sample` events as fast as the bus takes
them (reliable, congestion control BLOCK); the recorder process writes them to MCAP; an
echo supervisor process answers `help.request`s. The figures come from the MCAP file
read back: `recorded` counts the samples in it, `events_per_s` divides them by the span
of their receive times. The round trip is a `help.request` from this process to the echo
responder and its `help.response` back, timed here, on an otherwise idle bus and again
while the publishers are running.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from rich.console import Console
from rich.table import Table

from agents.runtime.bus import BusConfig, open_session, wait_for_recorder
from agents.runtime.ports import OutputPort
from agents.runtime.version import code_version
from bus_schema import decode, key_expr
from bus_schema.events import AgentBye, AgentHello, HelpRequest, HelpResponse, LoadSample
from coordinator.session.bus_access import wait_token
from coordinator.session.processes import Child, cli_command, open_hub, stop_all

BENCH_ID = "bench"


def publisher_main(session: str, agent_id: str, events: int, size: int, bus: BusConfig) -> None:
    z = open_session(bus)
    port = OutputPort(z, session, agent_id)
    wait_for_recorder(z, session, 20.0)
    port.emit(AgentHello(agent_id, "bench-publisher", {"events": events, "size": size}, 0,
                         code_version()), 0)
    payload = os.urandom(max(0, size - 60))
    for i in range(events):
        port.emit(LoadSample(i, payload), i)
    port.emit(AgentBye("done", "", 0, port.published + 1), events)
    time.sleep(0.5)  # let the last batch leave before the session closes
    port.close()
    z.close()


class _Prober:
    def __init__(self, z: zenoh.Session, session: str) -> None:
        self.port = OutputPort(z, session, BENCH_ID)
        self._event = threading.Event()
        self._want = ""
        self._sub = z.declare_subscriber(key_expr(session, "*", HelpResponse.STREAM), self._on)
        self.n = 0

    def _on(self, sample: zenoh.Sample) -> None:
        env = decode(sample.payload.to_bytes())
        if isinstance(env.body, HelpResponse) and env.body.request_id == self._want:
            self._event.set()

    def round_trip(self, timeout_s: float = 5.0) -> float | None:
        self.n += 1
        self._want = f"rtt-{self.n}"
        self._event.clear()
        t = time.perf_counter()
        self.port.emit(HelpRequest(self._want, BENCH_ID, "bench", "none", 0.0, 1.0,
                                   "wait", 0, True), self.n)
        if not self._event.wait(timeout_s):
            return None
        return (time.perf_counter() - t) * 1e3

    def sample(self, n: int, stop: threading.Event | None = None) -> list[float]:
        out = []
        for _ in range(n):
            if stop is not None and stop.is_set():
                break
            rtt = self.round_trip()
            if rtt is not None:
                out.append(rtt)
            time.sleep(0.002)
        return out

    def close(self) -> None:
        self._sub.undeclare()
        self.port.close()


def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 3) if values else None


def run_bench(events: int, publishers: int, size: int, rtt_samples: int,
              out: Path | None) -> dict[str, Any]:
    session = f"bench-{os.getpid()}-{int(time.time())}"
    out_dir = out or Path("runs") / session
    out_dir.mkdir(parents=True, exist_ok=True)
    mcap_path = out_dir / "bench.mcap"
    stats_path = out_dir / "recorder-stats.json"
    hub, z = open_hub(lambda hub: BusConfig(listen=(hub,)))
    logs = out_dir / "logs"
    recorder = Child("recorder", cli_command("record", "--session", session, "--out",
                                             str(mcap_path), "--stats", str(stats_path),
                                             "--connect", hub), logs / "recorder.log")
    echo = Child("echo", cli_command("agent", "echo", "--id", "echo", "--session", session,
                                     "--connect", hub), logs / "echo.log")
    per = [events // publishers + (1 if i < events % publishers else 0) for i in range(publishers)]
    pubs = [Child(f"pub{i}", cli_command("bench-publisher", "--session", session, "--id",
                                         f"pub{i}", "--events", str(n), "--size", str(size),
                                         "--connect", hub), logs / f"pub{i}.log")
            for i, n in enumerate(per)]
    children = [recorder, echo, *pubs]
    prober = _Prober(z, session)
    try:
        recorder.start()
        if not wait_token(z, session, "recorder", 30.0):
            raise RuntimeError(f"the recorder did not start:\n{recorder.log_tail()}")
        echo.start()
        _wait(lambda: prober.round_trip(1.0) is not None, 30.0, "the echo responder")
        time.sleep(0.5)
        idle = prober.sample(rtt_samples)
        t_pub = time.perf_counter()
        for p in pubs:
            p.start()
        stop = threading.Event()
        loaded: list[float] = []
        th = threading.Thread(target=lambda: loaded.extend(prober.sample(rtt_samples, stop)))
        th.start()
        for p in pubs:
            assert p.proc is not None
            p.proc.wait(timeout=600)
            p.poll()
        stop.set()
        th.join()
        publish_wall = time.perf_counter() - t_pub
        _wait_progress(lambda: _recorded(stats_path), events + 3 * publishers, "the recorder")
    finally:
        prober.close()
        stop_all([echo])
        stop_all([recorder], timeout_s=60.0)
        stop_all(children, timeout_s=5.0)
        z.close()
    return _figures(mcap_path, events, publishers, size, idle, loaded, publish_wall,
                    json.loads(stats_path.read_text()) if stats_path.exists() else {},
                    [p.exit_code for p in pubs])


def _recorded(stats_path: Path) -> int:
    try:
        return int(json.loads(stats_path.read_text())["recorded"])
    except (OSError, ValueError, KeyError):
        return 0


def _wait_progress(count: Any, target: int, what: str, stall_s: float = 30.0) -> None:
    """Wait until `count()` reaches `target`, for as long as it keeps moving."""
    last, since = -1, time.monotonic()
    while (n := count()) < target:
        if n != last:
            last, since = n, time.monotonic()
        elif time.monotonic() - since > stall_s:
            raise RuntimeError(f"{what} stalled at {n} of {target} for {stall_s:.0f} s")
        time.sleep(0.1)


def _wait(cond: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.1)
    raise RuntimeError(f"timed out waiting for {what}")


def _figures(mcap_path: Path, events: int, publishers: int, size: int, idle: list[float],
             loaded: list[float], publish_wall: float, rec: dict[str, Any],
             exit_codes: list[int | None]) -> dict[str, Any]:
    from recorder.reader import scan

    raw = scan(mcap_path)
    sample_channels = {cid for cid, ch in raw.channels.items()
                       if ch.metadata.get("kind") == LoadSample.KIND}
    times = [m.log_time for m in raw.messages if m.channel_id in sample_channels]
    recorded = len(times)
    span = (max(times) - min(times)) / 1e9 if recorded > 1 else 0.0
    return {
        "published": events,
        "recorded": recorded,
        "lost": events - recorded,
        "gaps": int(rec.get("gaps", 0)),
        "events_per_s": round(recorded / span, 1) if span > 0 else None,
        "publish_wall_s": round(publish_wall, 3),
        "rtt_ms_p50": _pct(idle, 50),
        "rtt_ms_p99": _pct(idle, 99),
        "rtt_samples": len(idle),
        "rtt_loaded_ms_p50": _pct(loaded, 50),
        "rtt_loaded_ms_p99": _pct(loaded, 99),
        "rtt_loaded_samples": len(loaded),
        "publishers": publishers,
        "size_bytes": size,
        "publisher_exit_codes": exit_codes,
        "mcap_complete": raw.complete,
        "mcap": str(mcap_path),
        "mcap_bytes": mcap_path.stat().st_size,
    }


def print_table(result: dict[str, Any]) -> None:
    t = Table(title="jisa bench bus")
    t.add_column("figure")
    t.add_column("value", justify="right")
    for k in ("published", "recorded", "lost", "gaps", "events_per_s", "rtt_ms_p50",
              "rtt_ms_p99", "rtt_loaded_ms_p50", "rtt_loaded_ms_p99", "mcap"):
        t.add_row(k, str(result[k]))
    Console().print(t)
