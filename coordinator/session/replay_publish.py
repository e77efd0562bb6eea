"""`jisa replay --publish`: play a recording back on the bus, like `rosbag play`.

Events go out in recorded order, paced by their recorded receive times divided by the
rate (0 = as fast as the bus takes them), under a new session id so that they cannot be
mistaken for the original run. With `--replace AGENT`, that agent's recorded outputs
are dropped and a live instance of it (same kind, config and seed as in its recorded
`agent.hello`) runs against the recorded inputs instead. The recorder's own events
(`gap`, `agent.lost`) are not re-published.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from rich.console import Console
from rich.progress import Progress

from agents.runtime.bus import BusConfig, open_session
from agents.runtime.ports import reliable_publisher
from bus_schema import encode
from bus_schema.events import AgentHello
from coordinator.session.launcher import wait_token
from coordinator.session.processes import Child, cli_command, free_port, stop_all
from recorder.reader import iter_recorded


def run_publish(path: Path, rate: float, replace: str | None, session: str | None,
                bus: BusConfig) -> int:
    console = Console(stderr=True)
    recs = list(iter_recorded(path))
    if not recs:
        console.print("[red]error:[/red] the recording is empty")
        return 1
    original = recs[0].envelope.session
    new_session = session or f"{original}-replay"
    if not bus.connect and bus.listen == ("tcp/127.0.0.1:0",):
        bus = dataclasses.replace(bus, listen=(f"tcp/127.0.0.1:{free_port()}",))
    z = open_session(bus)
    console.print(f"publishing {len(recs)} events of session {original} as {new_session} on "
                  f"{', '.join(bus.connect or bus.listen)}")
    live: Child | None = None
    if replace is not None:
        hello = next((r.envelope.body for r in recs if r.envelope.source == replace
                      and isinstance(r.envelope.body, AgentHello)), None)
        if hello is None:
            console.print(f"[red]error:[/red] no agent {replace!r} in the recording")
            return 2
        import json

        assert isinstance(hello, AgentHello)
        live = Child(replace, cli_command(
            "agent", hello.agent_kind, "--id", replace, "--session", new_session,
            "--seed", str(hello.seed), "--config", json.dumps(hello.config),
            "--connect", (bus.connect or bus.listen)[0]), path.parent / f"replay-{replace}.log")
        live.start()
        if not wait_token(z, new_session, replace, 30.0):
            console.print(f"[red]error:[/red] live {replace} did not start:\n{live.log_tail()}")
            stop_all([live])
            return 1
    pubs: dict[str, object] = {}
    sent = 0
    t0_rec = recs[0].log_time_ns
    t0 = time.monotonic()
    try:
        with Progress(console=console, transient=True,
                      disable=not console.is_terminal) as progress:
            task = progress.add_task("replaying", total=len(recs))
            for r in recs:
                env = r.envelope
                if env.source == "recorder" or env.source == replace:
                    progress.advance(task)
                    continue
                if rate > 0:
                    delay = t0 + (r.log_time_ns - t0_rec) / 1e9 / rate - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                out = dataclasses.replace(env, session=new_session)
                pub = pubs.get(out.key)
                if pub is None:
                    pub = pubs[out.key] = reliable_publisher(z, out.key)
                pub.put(encode(out))  # type: ignore[attr-defined]
                sent += 1
                progress.advance(task)
        time.sleep(0.5)
    finally:
        if live is not None:
            stop_all([live])
        z.close()
    console.print(f"published {sent} events in {time.monotonic() - t0:.2f} s")
    return 0
