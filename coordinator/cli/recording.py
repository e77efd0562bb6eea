"""`jisa info`, `recover`, `replay`, `inspect` and `view`: the commands that read a
recording.
The tables and exit codes of `replay --verify` and `inspect` wrap `recorder.replay.verify`
and `recorder.inspect.digest_session`; heavy imports stay inside the commands.

What they read goes through `read_checked`: a damaged or partly unreadable recording is
refused (exit 1, one line naming the damage) unless `--allow-damaged`; a recording cut
short (its recorder was killed) is read up to the cut with a note, and quarantined
messages are skipped with a note. A recording that holds no event at all (cut before its
first chunk) is refused (exit 1). `info` reads any MCAP file and never refuses damage:
it names it and exits 1.

Outputs are checked before the work (`common.output_dir`, `common.output_file`, which
every command shares): a directory on a virtual file system (/proc, /sys, /dev) or a
device given as a directory is refused, and so is a new file there."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from bus_schema import BusSchemaError
from coordinator.cli.common import (
    Connect,
    Listen,
    Mode,
    ZenohConfig,
    bus_config,
    bus_failure,
    fail,
    output_dir,
    output_file,
    recording_file,
    session_id_option,
    unreadable,
)
from coordinator.cli.tables import print_table
from recorder import puzzle_fold, slam_fold  # noqa: F401 - register their folds
from recorder.inspect import FOLDS, digest_session
from recorder.reader import Recording, read_recording
from recorder.replay import verify_recording

if TYPE_CHECKING:
    from agents.runtime.bus import BusConfig

AllowDamaged = Annotated[bool, typer.Option(
    "--allow-damaged", help="Read what is readable of a damaged recording instead of "
    "refusing it (the damage is noted).")]


def _note(message: str) -> None:
    typer.secho(f"note: {message}", fg=typer.colors.YELLOW, err=True)


def _write_text(path: Path, text: str) -> None:
    try:
        path.write_text(text)
    except OSError as exc:
        raise fail(f"cannot write {path}: {exc.strerror}", code=1) from None


def read_checked(path: Path, allow_damaged: bool) -> Recording:
    """The recording's readable events, or exit: 2 for a file that is not a jisa
    recording, 1 for a damaged one (unless `allow_damaged`)."""
    try:
        rec = read_recording(path)
    except BusSchemaError as exc:
        raise unreadable(path, exc) from None
    d = rec.damage
    if not rec.events:
        why = f" (it ends early: {d.cut})" if not d.complete else \
            f" (what it held is damaged: {d.describe()})" if d.damaged else ""
        raise fail(f"{path} holds no event{why}: nothing to read", code=1)
    if not d.complete:
        _note(f"{path} ends early (its recorder did not finish it); reading up to its last "
              f"complete chunk. `jisa recover {path} -o FIXED.mcap` writes a complete copy.")
    if d.quarantined:
        _note(f"{d.quarantined} quarantined message(s) skipped (the recorder rejected them; "
              f"first: {d.quarantine_reasons[0]})")
    if d.damaged:
        if not allow_damaged:
            raise fail(f"{path} is damaged: {d.describe()} (--allow-damaged reads the rest; "
                       f"`jisa recover` saves the undamaged chunks)", code=1)
        _note(f"{path} is damaged: {d.describe()}; going on with the {len(rec.events)} "
              "readable event(s)")
    return rec


def run_verify(path: Path, only: set[str] | None, json_out: Path | None,
               allow_damaged: bool = False) -> int:
    console = Console()
    errors = Console(stderr=True)
    report = verify_recording(read_checked(path, allow_damaged), only)
    if report.unknown:
        errors.print(f"[red]error:[/red] no agent {', '.join(map(repr, report.unknown))} in the "
                      f"recording (it holds: {', '.join(report.sources) or 'nothing'})")
        return 2
    if report.code_version_mismatch:
        versions = sorted(set(report.code_version_mismatch.values()))
        console.print(f"[yellow]note:[/yellow] recorded by code version {', '.join(versions)}; "
                      f"replaying with the current code. Divergences may come from the change.")
    t = Table(title=f"replay --verify {path}")
    for col in ("agent", "kind", "inputs fed", "outputs compared", "checkpoints",
                "divergences", "replay CPU s", "recorded CPU s"):
        t.add_column(col, justify="right" if col not in ("agent", "kind") else "left")
    for a in report.agents:
        t.add_row(a.agent, a.kind, str(a.inputs_fed), str(a.outputs_compared),
                  str(a.checkpoints), str(len(a.divergences)) if not a.divergences
                  else f"[red]{len(a.divergences)}[/red]", f"{a.replay_cpu_s:.3f}",
                  f"{a.recorded_cpu_s:.3f}")
    print_table(t, console)
    for source, why in sorted(report.skipped.items()):
        console.print(f"  not replayed: {source}: {why}")
    for a in report.agents:
        if a.note:
            console.print(f"  note: {a.agent}: {a.note}")
    replay_cpu = sum(a.replay_cpu_s for a in report.agents)
    agents_cpu = sum(a.recorded_cpu_s for a in report.agents)
    wall = report.session_wall_s
    console.print(f"replay CPU {replay_cpu:.2f} s; the agents' processes used {agents_cpu:.2f} s;"
                  f" the session took {wall:.2f} s of wall time (replay / session wall = "
                  f"{replay_cpu / wall if wall else 0:.2f})")
    for d in report.divergences:
        console.print(f"[red]DIVERGENCE[/red] {d.describe()}")
    if json_out:
        _write_text(json_out, json.dumps({
            "ok": report.ok, "events": report.events,
            "session_wall_s": report.session_wall_s, "replay_cpu_s": replay_cpu,
            "replay_to_session_wall": replay_cpu / wall if wall else None,
            "agents_cpu_s": agents_cpu,
            "agents": [{"agent": a.agent, "kind": a.kind, "inputs_fed": a.inputs_fed,
                        "outputs_compared": a.outputs_compared, "checkpoints": a.checkpoints,
                        "divergences": [d.describe() for d in a.divergences],
                        "replay_cpu_s": a.replay_cpu_s, "recorded_cpu_s": a.recorded_cpu_s}
                       for a in report.agents],
            "skipped": report.skipped, "recording": report.damage.to_json(),
        }, indent=2))
    if not report.agents:
        errors.print("[red]nothing to verify:[/red] the recording holds no replayable agent")
        return 1
    partial = " in what is readable of the damaged recording" if report.damage.damaged else ""
    console.print(f"[green]no divergence[/green]{partial}" if report.ok
                  else f"[red]{len(report.divergences)} divergence(s)[/red]{partial}")
    return 0 if report.ok else 1


def run_inspect(path: Path, at: float | None, out: Path | None,
                allow_damaged: bool = False) -> int:
    console = Console()
    rec = read_checked(path, allow_damaged)
    events = rec.envelopes
    if at is not None:
        events = [e for e in events if e.stamp_ns <= at * 1e9]
    d = digest_session(events)
    t = Table(title=f"{path}: agents")
    for col in ("agent", "kind", "outputs", "ended"):
        t.add_column(col)
    for name, a in sorted(d.agents.items()):
        t.add_row(name, a["kind"], str(a["outputs"]), a["ended"])
    print_table(t, console)
    k = Table(title="events by kind")
    k.add_column("kind")
    k.add_column("count", justify="right")
    for kind, n in sorted(d.events_by_kind.items()):
        k.add_row(kind, str(n))
    print_table(k, console)
    if d.requests:
        r = Table(title="requests by task and outcome")
        r.add_column("task")
        r.add_column("outcomes")
        for task, c in sorted(d.requests.items()):
            r.add_row(task, ", ".join(f"{o}: {n}" for o, n in sorted(c.items())))
        print_table(r, console)
    _puzzle_table(events, console)
    console.print(f"interventions: {dict(d.interventions) or 'none'}; gaps: {len(d.gaps)}; "
                  f"errors: {len(d.errors)}; quarantined: {rec.damage.quarantined}; "
                  f"simulated time {d.last_stamp_ns / 1e9:.2f} s")
    if rec.damage.damaged:
        console.print(f"[red]damaged:[/red] {rec.damage.describe()}")
    for err in d.errors[:10]:
        console.print(f"  error from {err['source']} ({err['stage']}): {err['reason']}")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        summary = d.to_json()
        summary["recording"] = rec.damage.to_json()
        for name, fold in sorted(FOLDS.items()):
            summary[name] = fold(events, out)
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        console.print(f"state written to {out}")
    return 0


def _puzzle_table(events: list[Any], console: Console) -> None:
    """Per puzzle of the recording (up to --at): accuracy once solved, next to its
    interaction counts, as `summary.json` has them."""
    from bus_schema.puzzle import PuzzleTruth
    from recorder.puzzle_summary import puzzle_summary

    if not any(isinstance(e.body, PuzzleTruth) for e in events):
        return
    rows = puzzle_summary(events)["puzzles"]
    t = Table(title="puzzles")
    cols = ("direct", "neighbor", "requests", "approved", "declined", "placed", "timed_out",
            "trim_edits", "open", "deleted_pieces", "supervisor_busy_s")
    for col in ("puzzle", "image", *(c.replace("_", " ") for c in cols)):
        t.add_column(col, justify="left" if col in ("puzzle", "image") else "right")
    for agent, row in sorted(rows.items()):
        cells = []
        for c in cols:
            v = row.get(c)
            cells.append("-" if v is None else f"{v:.1%}" if c in ("direct", "neighbor")
                         else f"{v:.1f}" if isinstance(v, float) else str(v))
        t.add_row(agent, str(row.get("image") or ""), *cells)
    print_table(t, console)


def recover(
    broken: Annotated[Path, typer.Argument(help="An MCAP file whose writer died.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="The complete, indexed file to "
                                      "write.")],
) -> None:
    """Turn an unfinished MCAP file into a complete, indexed one."""
    from recorder.recover import recover as do_recover

    recording_file(broken, note_truncation=False)
    if out.exists() and out.resolve() == broken.resolve():
        raise fail("recover writes a new file: the output must differ from the input")
    output_file(out, "-o")
    try:
        report = do_recover(broken, out)
    except ValueError as exc:
        raise fail(str(exc)) from None
    state = ("was already complete" if report.was_complete
             else f"ended early ({report.stopped_at}); everything before the cut is kept")
    typer.echo(f"saved {report.messages} events on {report.channels} channels to {out}; "
               f"the input {state}")
    if report.damage.damaged:
        typer.echo(f"skipped what is damaged: {report.damage.describe()}")


def _topic_globs(topics: str | None) -> list[str]:
    if topics is None:
        return []
    globs = [g.strip() for g in topics.split(",")]
    if not all(globs):
        raise fail(f"--topics {topics!r}: give GLOB[,GLOB], e.g. 'slam.*' or 'robot/*' "
                   "(no empty globs)")
    return globs


def replay(
    recording: Annotated[Path, typer.Argument(help="A session.mcap.")],
    verify: Annotated[bool, typer.Option("--verify", help="Re-run every agent's reducer on "
                                         "its recorded inputs and compare every output.")
                      ] = False,
    agent: Annotated[list[str] | None, typer.Option("--agent", help="Only these agents "
                                                    "(repeatable).")] = None,
    publish: Annotated[bool, typer.Option("--publish", help="Re-publish the recorded events "
                                          "on the bus, like rosbag play; the first line says "
                                          "where, and how to watch it.")] = False,
    rate: Annotated[float, typer.Option(help="With --publish: speed factor over the recorded "
                                        "times (0 = as fast as possible).")] = 1.0,
    replace: Annotated[str | None, typer.Option(help="With --publish: drop this agent's "
                                                "recorded outputs and run a live instance "
                                                "against the recorded inputs.")] = None,
    session: Annotated[str | None, typer.Option(help="With --publish: session id to publish "
                                                "under (default `<recorded>-replay`).")] = None,
    loop: Annotated[bool, typer.Option("--loop", help="With --publish: play it again from "
                                       "the start, pass after pass, until Ctrl-C (a consumer "
                                       "that joins late gets the start on the next pass).")
                    ] = False,
    topics: Annotated[str | None, typer.Option(
        "--topics", metavar="GLOB[,GLOB]", help="With --publish: only the events whose kind "
        "(`slam.*`), source (`robot`), `source/kind` (`robot/*`) or key expression matches; "
        "session.start and agent.hello are always published.")] = None,
    start: Annotated[float | None, typer.Option(
        "--start", metavar="S", help="With --publish: begin at simulated second S (earlier "
        "events are skipped, except session.start and agent.hello, sent first).")] = None,
    connect: Connect = None,
    listen: Listen = None,
    json_out: Annotated[Path | None, typer.Option("-o", "--out", "--json", help="With "
                                                  "--verify: write the report here (JSON)."
                                                  )] = None,
    allow_damaged: AllowDamaged = False,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Deterministic replay of a recording: --verify compares byte for byte, --publish
    plays it back on the bus (watch it with `jisa view --live SESSION --connect
    ENDPOINT`, as its first line says)."""
    if verify == publish:
        raise fail("say what to do: --verify or --publish")
    recording_file(recording, note_truncation=False)
    if verify:
        for given, flag in ((loop, "--loop"), (topics is not None, "--topics"),
                            (start is not None, "--start"), (replace is not None, "--replace")):
            if given:
                raise fail(f"{flag} applies to --publish, not --verify")
        if json_out is not None:
            output_file(json_out, "--json")
        raise typer.Exit(run_verify(recording, set(agent) if agent else None, json_out,
                                    allow_damaged))
    from coordinator.session.replay_publish import PlanError, plan, run_publish

    if json_out is not None:
        raise fail("--json applies to --verify (--publish writes no report)")
    if not rate >= 0:
        raise fail("--rate must be >= 0")
    if start is not None and not 0 <= start < float("inf"):
        raise fail(f"--start must be >= 0 (simulated seconds), not {start:g}")
    if loop and replace is not None:
        raise fail("--loop cannot be used with --replace: the live agent would see its "
                   "inputs again on every pass")
    globs = _topic_globs(topics)
    if session is not None:
        session_id_option(session)
    bus = bus_config("peer", connect, listen, zenoh_config)
    rec = read_checked(recording, allow_damaged)
    try:
        plan(rec.events, replace, globs, start or 0.0)
    except PlanError as exc:
        raise fail(str(exc)) from None
    try:
        code = run_publish(rec.events, rate, replace, session, bus, topics=globs,
                           start_s=start or 0.0, loop=loop, log_dir=recording.parent)
    except BusSchemaError as exc:
        raise unreadable(recording, exc) from None
    raise typer.Exit(code)


def inspect(
    recording: Annotated[Path, typer.Argument(help="A session.mcap.")],
    at: Annotated[float | None, typer.Option(help="Fold the session up to this simulated "
                                             "time (seconds; default: the end).")] = None,
    out: Annotated[Path | None, typer.Option("-o", "--out", help="Write the state (PNG "
                                             "images, JSON summary) to this directory.")
                   ] = None,
    allow_damaged: AllowDamaged = False,
) -> None:
    """Print what a recording contains; with -o/--out, write the state at --at."""
    recording_file(recording, note_truncation=False)
    if at is not None and not at >= 0:
        raise fail(f"--at must be >= 0 (simulated seconds), not {at:g}")
    if out is not None:
        output_dir(out, "--out")
    raise typer.Exit(run_inspect(recording, at, out, allow_damaged))


def view(
    recording: Annotated[Path | None, typer.Argument(help="A session.mcap (not with "
                                                     "--live).")] = None,
    out: Annotated[Path | None, typer.Option("-o", "--out", help="The .rrd file to write.")
                   ] = None,
    live: Annotated[str | None, typer.Option("--live", help="Project session S live from "
                                             "the bus instead of a recording.")] = None,
    url: Annotated[str | None, typer.Option(help="With --live: stream to a running viewer, "
                                            "e.g. rerun+http://127.0.0.1:9876/proxy.")] = None,
    spawn: Annotated[bool, typer.Option("--spawn", help="With --live: spawn a viewer.")
                     ] = False,
    foxglove: Annotated[bool, typer.Option(
        "--foxglove", help="With --live: serve the session to Foxglove (its WebSocket "
        "connection) instead of Rerun: the messages of `jisa export --foxglove`.")] = False,
    foxglove_port: Annotated[int | None, typer.Option(
        "--foxglove-port", metavar="PORT", help="With --foxglove: the server's port "
        "(default 8765; 0: one the OS picks, the first line says which).")] = None,
    foxglove_host: Annotated[str | None, typer.Option(
        "--foxglove-host", metavar="HOST", help="With --foxglove: the address the server "
        "listens on (default 127.0.0.1; 0.0.0.0: every interface).")] = None,
    connect: Connect = None,
    mode: Mode = "peer",
    allow_damaged: AllowDamaged = False,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Convert a recording to a Rerun file with a saved blueprint (open it with
    `rerun FILE.rrd`), or with --live project a running session as it happens (to Rerun,
    or with --foxglove to Foxglove)."""
    import time

    if out is not None and out.suffix != ".rrd":
        raise fail("the output file must end in .rrd")
    if foxglove:
        if live is None:
            raise fail("--foxglove serves a running session: give --live SESSION (for a "
                       "recording: jisa export --foxglove)")
        if out is not None or url is not None or spawn:
            raise fail("--foxglove serves the session to Foxglove: not with -o, --url or "
                       "--spawn (those are Rerun's)")
        session_id_option(live, "--live")
        raise typer.Exit(run_foxglove(live, bus_config(mode, connect, None, zenoh_config),
                                      foxglove_host, foxglove_port))
    for given, flag in ((foxglove_port, "--foxglove-port"),
                        (foxglove_host, "--foxglove-host")):
        if given is not None:
            raise fail(f"{flag} applies to --foxglove")
    if out is not None:
        output_file(out, "-o")
    if live is not None:
        from viewer.live import run_live

        if recording is not None:
            raise fail("--live projects the bus: give no recording")
        if out is None and url is None and not spawn:
            raise fail("--live needs somewhere to go: -o FILE.rrd, --url or --spawn")
        session_id_option(live, "--live")
        from zenoh import ZError

        bus = bus_config(mode, connect, None, zenoh_config)
        try:
            n = run_live(live, bus, out, url, spawn)
        except ZError as exc:
            raise bus_failure(exc, bus) from None
        typer.echo(f"{n} events projected live", err=True)
        return
    from viewer.rrd import convert_events

    if recording is None:
        raise fail("give a recording (SESSION.mcap) and -o FILE.rrd, or --live SESSION")
    if out is None:
        raise fail("give -o FILE.rrd")
    recording_file(recording, note_truncation=False)

    t = time.perf_counter()
    n = convert_events(read_checked(recording, allow_damaged).envelopes, out)
    typer.echo(f"{n} events projected to {out} in {time.perf_counter() - t:.1f} s")


def run_foxglove(session: str, bus: BusConfig, host: str | None, port: int | None) -> int:
    """`view --live --foxglove`: the server first (a taken port fails before the bus is
    opened), then the first line says where to connect; 0 once stopped. `host` and
    `port` default to the server's own (`viewer.foxglove_live`)."""
    if port is not None and not 0 <= port <= 65535:
        raise fail(f"--foxglove-port must be 0..65535, not {port}")
    from zenoh import ZError

    from viewer.foxglove_live import (
        DEFAULT_HOST,
        DEFAULT_PORT,
        FoxgloveServeError,
        FoxgloveServer,
        serve_live,
    )

    try:
        server = FoxgloveServer(DEFAULT_HOST if host is None else host,
                                DEFAULT_PORT if port is None else port,
                                name=f"jisa {session}").start()
    except FoxgloveServeError as exc:
        raise fail(str(exc)) from None
    try:
        typer.echo(f"Foxglove: open {server.url} in Foxglove (Open connection > Foxglove "
                   "WebSocket)")
        if server.app_url:
            typer.echo(f"  or in Foxglove's web app: {server.app_url}")
        n = serve_live(session, bus, server)
    except ZError as exc:
        raise bus_failure(exc, bus) from None
    finally:
        server.stop()
    typer.echo(f"{n} events of session {session} served to Foxglove as {server.sent} "
               "messages", err=True)
    return 0


def _size(n: int) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024  # type: ignore[assignment]
    raise AssertionError


def run_info(path: Path, json_out: Path | None) -> int:
    """The info screen; 0, or 1 for a damaged recording or one that holds nothing."""
    import datetime

    from recorder.info import recording_info
    from recorder.reader import NotMcapError

    console = Console(highlight=False, soft_wrap=True)
    try:
        info = recording_info(path)
    except NotMcapError as exc:
        raise fail(str(exc)) from None
    d = info.damage
    index = "indexed" if info.indexed else "[yellow]not indexed[/yellow] (counted record by " \
        "record)"
    chunks = f"{info.chunks} chunk(s)" + (f" ({', '.join(info.compression)})"
                                         if info.compression else "")
    console.print(f"[bold]{path}[/bold]: {_size(info.size_bytes)}, {chunks}, {index}"
                  + (f", profile {info.profile}" if info.profile else ""))
    about = [f"scenario {info.scenario}"] if info.scenario is not None else []
    if info.seed is not None:
        about.append(f"seed {info.seed}")
    if info.code_version:
        about.append(f"code {info.code_version}")
    console.print(f"session {info.session or '(unknown)'}"
                  + (f" ({', '.join(about)})" if about else ""))
    times = []
    if info.sim_duration_s is not None:
        times.append(f"simulated {info.sim_start_s:.2f}-{info.sim_end_s:.2f} s "
                     f"({info.sim_duration_s:.2f} s)")
    if info.wall_duration_s is not None and info.wall_start_ns is not None:
        began = datetime.datetime.fromtimestamp(info.wall_start_ns / 1e9, datetime.UTC)
        times.append(f"wall {info.wall_duration_s:.2f} s from {began:%Y-%m-%d %H:%M:%S} UTC")
    if times:
        console.print("; ".join(times))
    readable = sum(c.readable for c in info.channels)
    console.print(f"{info.messages} message(s) on {len(info.channels)} channel(s): "
                  f"{info.events} event(s), {info.quarantined} quarantined"
                  + (f"; {readable} readable" if readable != info.messages else ""))
    if info.agents:
        t = Table(title="agents")
        t.add_column("agent")
        t.add_column("kind")
        t.add_column("events", justify="right")
        for a in info.agents:
            t.add_row(a.id, a.kind, str(a.events))
        print_table(t, console)
    prefixes = {c.topic.split("/", 2)[1] for c in info.channels if c.source}
    prefix = f"jisa/{prefixes.pop()}/" if len(prefixes) == 1 else ""
    if info.channels:
        damaged = d.damaged or any(c.readable != c.messages for c in info.channels)
        t = Table(title=f"channels (topics{' under ' + prefix if prefix else ''})")
        for col in ("topic", "messages", *(("readable",) if damaged else ()), "encoding",
                    "schema"):
            t.add_column(col, justify="right" if col in ("messages", "readable") else "left")
        for c in info.channels:
            topic = c.topic[len(prefix):] if prefix and c.topic.startswith(prefix) else c.topic
            cell = (str(c.readable) if c.readable == c.messages
                    else f"[red]{c.readable}[/red]",) if damaged else ()
            t.add_row(topic, str(c.messages), *cell, c.encoding, c.schema)
        print_table(t, console)
    for reason in info.quarantine_reasons[:3]:
        console.print(f"  quarantined: {reason}")
    if not d.complete:
        console.print(f"[yellow]cut short:[/yellow] {d.cut} (its recorder did not finish "
                      f"it); `jisa recover {path} -o FIXED.mcap` writes a complete copy")
    elif not info.indexed:
        console.print("[yellow]note:[/yellow] the summary section is missing or damaged; "
                      "counted record by record")
    if d.damaged:
        console.print(f"[red]damaged:[/red] {d.describe()}")
    if not info.messages:
        console.print("[red]empty:[/red] the file holds no message")
    if json_out is not None:
        _write_text(json_out, json.dumps(info.to_json(), indent=2) + "\n")
        console.print(f"written to {json_out}")
    return 1 if d.damaged or not info.messages else 0


def info(
    recording: Annotated[Path, typer.Argument(help="An MCAP recording (session.mcap).")],
    json_out: Annotated[Path | None, typer.Option("-o", "--out", "--json", help="Write the "
                                                  "same as JSON here.")] = None,
) -> None:
    """What a recording holds, like `mcap info`: size, compression and chunks, session and
    scenario, simulated and wall duration, agents, every channel with its message count,
    encoding and schema, quarantined messages and damage (exit 1 if damaged)."""
    recording_file(recording, note_truncation=False)
    if json_out is not None:
        output_file(json_out, "--json")
    raise typer.Exit(run_info(recording, json_out))
