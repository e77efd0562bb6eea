"""`jisa replay --publish`: play a recording back on the bus, like `rosbag play`.

Events go out in recorded order, paced by their recorded receive times divided by the
rate (0 = as fast as the bus takes them), under a new session id so that they cannot be
mistaken for the original run. With `--replace AGENT`, that agent's recorded outputs
are dropped and a live instance of it (same kind, config and seed as in its recorded
`agent.hello`) runs against the recorded inputs instead. The recorder's own events
(`gap`, `agent.lost`) are not re-published.

What is published (`plan`): with `--topics GLOB[,GLOB]` only the events whose kind
(`slam.delta`), source (`robot`), `source/kind` (`robot/slam.*`) or recorded key
expression matches one of the globs; with `--start S` only the events stamped at or
after simulated second S, paced from the first of them. `session.start` and every
`agent.hello` (`KEPT_KINDS`) are published whatever `--topics` and `--start` say, so
that a consumer can initialise: those stamped before S go out first, unpaced. With
`--loop` the whole plan is published again, pass after pass, until Ctrl-C; each pass
repeats the same events with the same sequence numbers.
"""

from __future__ import annotations

import dataclasses
import logging
import signal
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path

from rich.console import Console
from rich.progress import Progress

from agents.runtime.bus import BusConfig, open_session
from agents.runtime.ports import reliable_publisher
from bus_schema import encode
from bus_schema.events import AgentHello
from coordinator.session.bus_access import wait_token
from coordinator.session.processes import Child, cli_command, free_port, stop_all
from recorder.reader import Recorded

log = logging.getLogger(__name__)

KEPT_KINDS = frozenset({"session.start", "agent.hello"})
"""Published whatever --topics and --start select: what consumers initialise from."""
PROGRESS_EVERY_S = 10.0
"""When stderr is not a terminal: one progress line this often."""


class PlanError(ValueError):
    """The options select nothing to publish (the message is for the user)."""


@dataclass(frozen=True)
class Step:
    record: Recorded
    paced: bool
    """False: sent at once, before the paced events (kept from before --start)."""


def matches(rec: Recorded, globs: Sequence[str]) -> bool:
    env = rec.envelope
    names = (env.kind, env.source, f"{env.source}/{env.kind}", rec.topic)
    return any(fnmatchcase(n, g) for g in globs for n in names)


def plan(recs: Sequence[Recorded], replace: str | None = None,
         topics: Sequence[str] = (), start_s: float = 0.0) -> list[Step]:
    """The events to publish, in the order they go out. Raises `PlanError` when the
    options leave nothing to publish but the kept events."""
    start_ns = start_s * 1e9
    early: list[Step] = []
    timed: list[Step] = []
    matched = False
    for r in recs:
        env = r.envelope
        if env.source == "recorder" or env.source == replace:
            continue
        chosen = not topics or matches(r, topics)
        matched = matched or (chosen and env.kind not in KEPT_KINDS)
        if env.stamp_ns >= start_ns and (chosen or env.kind in KEPT_KINDS):
            timed.append(Step(r, True))
        elif env.kind in KEPT_KINDS:
            early.append(Step(r, False))
    if topics and not matched:
        kinds = sorted({r.envelope.kind for r in recs})
        raise PlanError(f"--topics {','.join(topics)} matches no event of the recording "
                        f"(its kinds: {', '.join(kinds)})")
    if not any(s.record.envelope.kind not in KEPT_KINDS for s in timed):
        last = max((r.envelope.stamp_ns for r in recs), default=0) / 1e9
        raise PlanError(f"--start {start_s:g} leaves nothing to publish: the recording's "
                        f"last {'selected ' if topics else ''}event is at simulated "
                        f"{last:.2f} s")
    return early + timed


def _duration(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    return f"{m} min {s} s" if m else f"{seconds:.1f} s"


def _watch_endpoint(endpoint: str) -> str:
    """The endpoint a consumer on this machine connects to."""
    for wildcard in ("0.0.0.0", "[::]"):
        endpoint = endpoint.replace(f"/{wildcard}:", "/127.0.0.1:")
    return endpoint


def run_publish(recs: Sequence[Recorded], rate: float, replace: str | None,
                session: str | None, bus: BusConfig, *, topics: Sequence[str] = (),
                start_s: float = 0.0, loop: bool = False,
                log_dir: Path | None = None) -> int:
    """Publish the planned events; returns the exit code. `recs` must not be empty and
    the options must plan something (`plan`)."""
    console = Console(stderr=True)
    out_console = Console()
    steps = plan(recs, replace, topics, start_s)
    original = recs[0].envelope.session
    new_session = session or f"{original}-replay"
    if not bus.connect and bus.listen == ("tcp/127.0.0.1:0",):
        bus = dataclasses.replace(bus, listen=(f"tcp/127.0.0.1:{free_port()}",))
    endpoint = (bus.connect or bus.listen)[0]
    watch = _watch_endpoint(endpoint)
    paced = [s.record.log_time_ns for s in steps if s.paced]
    span_s = (paced[-1] - paced[0]) / 1e9 if paced else 0.0
    length = (f"about {_duration(span_s / rate)} a pass at rate {rate:g}" if rate > 0
              else "as fast as the bus takes them")
    selected = []
    if topics:
        selected.append(f"--topics {','.join(topics)}")
    if start_s:
        selected.append(f"from simulated {start_s:g} s")
    what = f" ({'; '.join(selected)}; session.start and agent.hello kept)" if selected else ""
    out_console.print(
        f"publishing {len(steps)} of {len(recs)} events of session {original} as "
        f"{new_session} on {endpoint}{what}, {length}{'; --loop: until Ctrl-C' if loop else ''}",
        soft_wrap=True, highlight=False)
    out_console.print(
        f"  watch it: jisa view --live {new_session} --connect {watch} --spawn   "
        f"(or -o FILE.rrd, or --foxglove for Foxglove); record it: jisa record --session "
        f"{new_session} --connect {watch} --out copy.mcap", soft_wrap=True, highlight=False)
    z = open_session(bus)
    # Ctrl-C and SIGTERM stop the replay at the next event. Set after Zenoh, which may
    # install handlers of its own; a flag, not KeyboardInterrupt, so that a signal that
    # lands while a put is blocked inside Zenoh is not lost.
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    live: Child | None = None
    if replace is not None:
        hello = next((r.envelope.body for r in recs if r.envelope.source == replace
                      and isinstance(r.envelope.body, AgentHello)), None)
        if hello is None:
            log.error("no agent %r in the recording", replace)
            z.close()
            return 2
        import json

        assert isinstance(hello, AgentHello)
        live = Child(replace, cli_command(
            "agent", hello.agent_kind, "--id", replace, "--session", new_session,
            "--seed", str(hello.seed), "--config", json.dumps(hello.config),
            "--connect", endpoint), (log_dir or Path.cwd()) / f"replay-{replace}.log")
        live.start()
        if not wait_token(z, new_session, replace, 30.0):
            log.error("live %s did not start:\n%s", replace, live.log_tail())
            stop_all([live])
            z.close()
            return 1
    pubs: dict[str, object] = {}
    sent = passes = 0
    t_start = time.monotonic()
    interrupted = False
    try:
        with Progress(console=console, transient=True,
                      disable=not console.is_terminal) as progress:
            while True:
                passes += 1
                label = f"pass {passes}, " if loop else ""
                task = progress.add_task(f"pass {passes}" if loop else "replaying",
                                         total=len(steps))
                t0 = time.monotonic()
                next_line = t0 + PROGRESS_EVERY_S
                for i, step in enumerate(steps):
                    if stop.is_set():
                        raise KeyboardInterrupt
                    env = step.record.envelope
                    if rate > 0 and step.paced:
                        delay = t0 + (step.record.log_time_ns - paced[0]) / 1e9 / rate \
                            - time.monotonic()
                        if delay > 0:
                            time.sleep(delay)
                    out = dataclasses.replace(env, session=new_session)
                    pub = pubs.get(out.key)
                    if pub is None:
                        pub = pubs[out.key] = reliable_publisher(z, out.key)
                    pub.put(encode(out))  # type: ignore[attr-defined]
                    sent += 1
                    where = f"{label}simulated {env.stamp_ns / 1e9:.1f} s"
                    progress.update(task, advance=1, description=where)
                    if not console.is_terminal and time.monotonic() >= next_line:
                        next_line += PROGRESS_EVERY_S
                        log.info("%d/%d events, %s", i + 1, len(steps), where)
                progress.remove_task(task)
                if not loop or stop.is_set():
                    if stop.is_set():
                        raise KeyboardInterrupt
                    break
            time.sleep(0.5)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if live is not None:
            stop_all([live])
        z.close()
    took = time.monotonic() - t_start
    tail = f" in {passes} pass(es)" if loop else ""
    if interrupted:
        out_console.print(f"stopped (Ctrl-C): published {sent} events{tail} in {took:.2f} s",
                          highlight=False)
        return 0 if loop else 130
    out_console.print(f"published {sent} events in {took:.2f} s", highlight=False)
    return 0
