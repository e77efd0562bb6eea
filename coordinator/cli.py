"""The `jisa` command line: a thin shell that parses arguments and calls the packages.

Every sub-command keeps its heavy imports (numpy, zenoh, rerun) inside its function so
that `jisa --help` stays fast.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from agents.puzzle import cli as puzzle_cli
from agents.robot import cli as slam_cli
from agents.runtime.outputs import unwritable

app = typer.Typer(
    name="jisa",
    help="Joint-Initiative Supervised Autonomy: launch multi-agent sessions on a Zenoh bus, "
    "record them to MCAP, replay and inspect them.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",  # docstrings flow as paragraphs
)
bench_app = typer.Typer(help="Benchmarks: print a table and write JSON.", no_args_is_help=True,
                        rich_markup_mode="markdown")
app.add_typer(bench_app, name="bench")
app.add_typer(puzzle_cli.app, name="puzzle", help="Jigsaw-puzzle solver (autonomous).")
app.add_typer(slam_cli.app, name="slam", help="Grid SLAM (RBPF) on logs and simulated worlds.")
bench_app.command("puzzle")(puzzle_cli.bench)
bench_app.command("slam")(slam_cli.bench)

Connect = Annotated[
    list[str] | None,
    typer.Option("--connect", help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 "
                 "(repeatable)."),
]
Listen = Annotated[
    list[str] | None,
    typer.Option("--listen", help="Zenoh endpoint to listen on (default tcp/127.0.0.1:0, "
                 "an OS-chosen loopback port)."),
]
Mode = Annotated[str, typer.Option("--mode", help="Zenoh mode: peer (default) or client "
                                   "(to reach a router).")]


def _fail(message: str, code: int = 2) -> typer.Exit:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    return typer.Exit(code)


def _endpoints(endpoints: list[str] | None, flag: str) -> list[str]:
    """Zenoh endpoints look like tcp/HOST:PORT; zenoh's own message for anything else is
    a Rust traceback."""
    import re

    for ep in endpoints or ():
        if not re.fullmatch(r"[a-z][a-z0-9-]*/[^\s/].*", ep):
            raise _fail(f"{flag} {ep!r} is not a Zenoh endpoint: write PROTOCOL/ADDRESS, "
                        "e.g. tcp/127.0.0.1:7447")
    return list(endpoints or ())


def _session_id(session: str, flag: str = "--session") -> str:
    from agents.runtime.envelope_names import validate_session_id

    try:
        validate_session_id(session)
    except ValueError as exc:
        raise _fail(f"{flag}: {exc}") from None
    return session


def _bus(mode: str, connect: list[str] | None, listen: list[str] | None) -> Any:
    from agents.runtime.bus import BusConfig

    _endpoints(connect, "--connect")
    _endpoints(listen, "--listen")
    if mode not in ("peer", "client"):
        raise _fail(f"--mode must be peer or client, not {mode!r}")
    if mode == "client" and not connect:
        raise _fail("--mode client needs --connect ENDPOINT (a router)")
    return BusConfig(mode=mode, listen=tuple(listen or ("tcp/127.0.0.1:0",)),  # type: ignore[arg-type]
                     connect=tuple(connect or ()))


def _recording(path: Path, *, note_truncation: bool = True) -> None:
    """A recording given on the command line must be an MCAP file; one that its recorder
    did not finish is read up to its last complete chunk, and the user is told so."""
    from recorder.reader import MAGIC

    if path.is_dir():
        raise _fail(f"{path} is a directory, not a recording (give its session.mcap)")
    if not path.is_file():
        raise _fail(f"{path}: no such file")
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
            f.seek(max(0, path.stat().st_size - len(MAGIC)))
            tail = f.read(len(MAGIC))
    except OSError as exc:
        raise _fail(f"cannot read {path}: {exc.strerror}") from None
    if head != MAGIC:
        raise _fail(f"{path} is not an MCAP recording" + ("" if head else " (it is empty)"))
    if note_truncation and (tail != MAGIC or path.stat().st_size < 2 * len(MAGIC)):
        typer.secho(f"note: {path} ends early (its recorder did not finish it); reading up to "
                    f"its last complete chunk. `jisa recover {path} -o FIXED.mcap` writes a "
                    "complete copy.", fg=typer.colors.YELLOW, err=True)


def _unreadable(recording: Path, exc: Exception) -> typer.Exit:
    return _fail(f"{recording}: an event cannot be read (not a jisa recording, or a damaged "
                 f"one): {exc}")


def _output_file(path: Path, flag: str, make_parent: bool = False) -> None:
    """Fail before the work, not after it, when an output file cannot be written
    (``make_parent``: the command creates the file's directory itself)."""
    reason = unwritable(path, flag, make_parent)
    if reason is not None:
        raise _fail(reason)


def _output_dir(path: Path, flag: str) -> None:
    """Create an output directory up front, with a one-line error if it cannot be."""
    if path.exists() and not path.is_dir():
        raise _fail(f"{flag} {path} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".jisa-write-probe"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise _fail(f"{flag} {path}: cannot write there ({exc.strerror})") from None


_BULKY = frozenset({"agents", "recorder", "events_by_kind", "placement", "mcap_complete"})


def _brief(summary: Any) -> Any:
    """The summary without its bulky parts (per-agent exit codes, per-kind counts,
    placements): what a person wants to read at the end of a session."""
    if isinstance(summary, dict):
        return {k: _brief(v) for k, v in summary.items() if k not in _BULKY}
    return summary


def _stack_dumps_on_sigusr1() -> None:
    """A process that does not stop when asked dumps its threads' stacks to its log on
    SIGUSR1 (the launcher sends it before SIGKILL), so a hang can be diagnosed."""
    import faulthandler
    import signal

    faulthandler.register(signal.SIGUSR1, all_threads=True)


def _sigterm_interrupts() -> None:
    """SIGTERM ends a session like Ctrl-C does: cleanly, with a finished recording."""
    import signal

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


@app.command()
def launch(
    scenario: Annotated[str, typer.Option(help="Scenario name (default full; see --list).")
                        ] = "",
    out: Annotated[Path | None, typer.Option(help="Output directory (default "
                                             "runs/`<session-id>`).")] = None,
    seed: Annotated[int, typer.Option(help="Session seed: same seed, same recording.")] = 0,
    session_id: Annotated[str | None, typer.Option(help="Session id (default derived from "
                                                   "scenario, seed and time).")] = None,
    router: Annotated[str | None, typer.Option(help="Connect every process to this Zenoh "
                                               "router instead of loopback peers.")] = None,
    sim_seconds: Annotated[float | None, typer.Option(help="Longest simulated duration "
                                                      "(default: the scenario's; a session "
                                                      "ends earlier once its work is done)."
                                                      )] = None,
    rate: Annotated[float | None, typer.Option(help="Simulated seconds per wall second "
                                               "(default: the scenario's; 0 = as fast as "
                                               "possible).")] = None,
    list_scenarios: Annotated[bool, typer.Option("--list", help="List scenarios and exit.")
                              ] = False,
    rrd: Annotated[bool, typer.Option("--rrd", help="Also write DIR/session.rrd (Rerun) at "
                                      "the end.")] = False,
    rerun: Annotated[bool, typer.Option("--rerun", help="Stream the session live to a Rerun "
                                        "viewer (spawned, or --rerun-url).")] = False,
    rerun_url: Annotated[str | None, typer.Option(help="With --rerun: a running viewer, e.g. "
                                                  "rerun+http://127.0.0.1:9876/proxy.")
                         ] = None,
    supervisor: Annotated[str, typer.Option(help="sim: the scenario's simulated supervisor; "
                                            "console: a person in the browser (prints the "
                                            "URL; rate 1 unless --rate).")] = "sim",
    image: Annotated[list[str] | None, typer.Option(
        "--image", help="Puzzle scenarios (puzzle, puzzle-sc, puzzle-autonomous, full): a "
        "photograph for a puzzle agent, a file or skimage:NAME, fitted to 672x504 (432 "
        "pieces of 28 px, as in the paper); repeatable, one agent each (default "
        "skimage:chelsea and skimage:coffee).")] = None,
    agents: Annotated[int | None, typer.Option(
        help="Puzzle scenarios: the number of puzzle agents, dealt the images in turn "
        "(default one per image).")] = None,
    mode: Annotated[str | None, typer.Option(
        help="Puzzle scenarios: autonomous (no requests), sc (the supervisor answers "
        "requests) or jisa (requests and interventions); default the scenario's.")] = None,
) -> None:
    """Run a full multi-process session: recorder, coordinator and agents as separate
    processes on Zenoh; leaves DIR/session.mcap and DIR/summary.json.

    `jisa launch --scenario puzzle --image A.jpg --image B.png --mode sc` runs a puzzle
    agent per image, the coordinator, the simulated supervisor and the recorder."""
    from coordinator.launcher import Launcher, default_session_id
    from coordinator.scenarios import DEFAULT_SCENARIO, SCENARIOS, get_scenario

    if list_scenarios:
        width = max(len(n) for n in SCENARIOS)
        for name in sorted(SCENARIOS):
            sc = SCENARIOS[name]()
            default = " (default)" if name == DEFAULT_SCENARIO else ""
            typer.echo(f"{name:{width}s}  {sc.description}{default}")
        return
    name = scenario or DEFAULT_SCENARIO
    if supervisor not in ("sim", "console"):
        raise _fail(f"--supervisor must be sim or console, not {supervisor!r}")
    if supervisor == "console" and rate is None:
        rate = 1.0  # a person answers in real time
    try:
        sc = get_scenario(name)
    except KeyError as exc:
        raise _fail(str(exc.args[0])) from None
    if image or agents is not None or mode is not None:
        from coordinator.puzzle_session import scenario_with_puzzles

        try:
            sc = scenario_with_puzzles(name, image, agents, mode)
        except ValueError as exc:
            raise _fail(str(exc)) from None
    sc = sc.with_overrides(sim_seconds, rate)
    if supervisor == "console":
        import dataclasses

        if not any(a.agent_id == "supervisor" for a in sc.agents):
            raise _fail(f"scenario {name!r} has no agent 'supervisor' for the console")
        sc = dataclasses.replace(sc, agents=tuple(
            dataclasses.replace(a, kind="console", config={}) if a.agent_id == "supervisor"
            else a for a in sc.agents))
    if seed < 0:
        raise _fail("--seed must be >= 0")
    if router is not None:
        _endpoints([router], "--router")
    if sim_seconds is not None and not sim_seconds > 0:
        raise _fail(f"--sim-seconds must be > 0, not {sim_seconds:g}")
    if rate is not None and not rate >= 0:
        raise _fail(f"--rate must be >= 0 (0 = as fast as possible), not {rate:g}")
    if session_id is not None:
        sid = _session_id(session_id, "--session-id")
    else:
        from agents.runtime.envelope_names import validate_session_id

        # named after the scenario that runs (with --mode, e.g. puzzle-sc)
        sid = default_session_id(sc.name, seed)
        try:
            validate_session_id(sid)
        except ValueError:
            raise _fail("the session id made from the scenario and --seed is too long: "
                        "give a shorter one with --session-id") from None
    out_dir = out or Path("runs") / sid
    _output_dir(out_dir, "--out")
    _sigterm_interrupts()
    live = None
    if rerun:
        live = ["--url", rerun_url] if rerun_url else ["--spawn"]
    if supervisor == "console":
        from agents.supervisor.console.server import echo_url_from_log

        echo_url_from_log(out_dir / "logs" / "supervisor.log")
    from coordinator.launcher import LaunchError

    try:
        result = Launcher(sc, seed, out_dir, sid, router=router, live_view=live).run()
    except LaunchError as exc:
        raise _fail(str(exc)) from None
    s = result.summary
    if rrd and (out_dir / "session.mcap").exists():
        from viewer.rrd import convert

        convert(out_dir / "session.mcap", out_dir / "session.rrd")
        s["rrd"] = str(out_dir / "session.rrd")
    typer.echo(json.dumps(_brief(s), indent=2))
    if not result.ok:
        raise _fail(f"session failed: {result.reason}", code=1)


@app.command()
def agent(
    kind: Annotated[str, typer.Argument(help="Agent kind (load, asker, echo, ...).")],
    id: Annotated[str, typer.Option("--id", help="Agent id, unique in the session.")],
    session: Annotated[str, typer.Option(help="Session id.")],
    seed: Annotated[int, typer.Option(help="The agent's seed.")] = 0,
    config: Annotated[str, typer.Option(help="Agent configuration as JSON.")] = "{}",
    connect: Connect = None,
    listen: Listen = None,
    mode: Mode = "peer",
    heartbeat_s: Annotated[float, typer.Option(help="Heartbeat period (wall seconds).")] = 1.0,
    lockstep: Annotated[bool, typer.Option("--lockstep", help="Consume inputs at the clock "
                                           "source's rounds (deterministic sessions).")] = False,
) -> None:
    """Run one agent against a bus (local peers or a remote router)."""
    from agents.runtime.catalog import UnknownAgentKind, make_reducer
    from agents.runtime.envelope_names import validate_agent_id
    from agents.runtime.shell import ShellConfig, run_agent

    _session_id(session)
    try:
        validate_agent_id(id)
        cfg = json.loads(config)
        if not isinstance(cfg, dict):
            raise ValueError("--config must be a JSON object")
        reducer = make_reducer(kind)
    except (ValueError, UnknownAgentKind) as exc:
        raise _fail(str(exc)) from None
    if not heartbeat_s > 0:
        raise _fail(f"--heartbeat-s must be > 0, not {heartbeat_s:g}")
    bus = _bus(mode, connect, listen)
    _stack_dumps_on_sigusr1()
    run_agent(reducer, ShellConfig(session=session, agent_id=id, seed=seed, config=cfg,
                                   bus=bus, heartbeat_s=heartbeat_s, lockstep=lockstep))


@app.command()
def console(
    session: Annotated[str, typer.Option(help="Session id.")],
    id: Annotated[str, typer.Option("--id", help="Agent id: one of the coordinator's "
                                    "supervisors.")] = "supervisor",
    host: Annotated[str, typer.Option(help="Address of the web page (another than loopback "
                                      "needs the token in the URL).")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port of the web page (0: a free port).")] = 0,
    token: Annotated[str, typer.Option(help="Token the URL must carry (default: none on "
                                       "loopback, a random one otherwise).")] = "",
    seed: Annotated[int, typer.Option(help="The agent's seed.")] = 0,
    connect: Connect = None,
    listen: Listen = None,
    mode: Mode = "peer",
    lockstep: Annotated[bool, typer.Option("--lockstep", help="Consume inputs at the clock "
                                           "source's rounds (sessions of jisa launch).")
                        ] = False,
) -> None:
    """A supervisor agent whose decisions come from a person: serves the supervisor
    console web page and prints its URL."""
    from agents.runtime.envelope_names import validate_agent_id
    from agents.runtime.shell import ShellConfig, run_agent
    from agents.supervisor.console.reducer import ConsoleSupervisor

    _session_id(session)
    try:
        validate_agent_id(id)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    if not 0 <= port <= 65535:
        raise _fail(f"--port must be 0-65535 (0: a free port), not {port}")
    if port:
        import socket

        try:  # the web server would find out only after joining the bus, as a traceback
            with socket.create_server((host, port)):
                pass
        except OSError as exc:
            raise _fail(f"cannot serve the console on {host}:{port}: {exc.strerror}") from None
    cfg = {"host": host, "port": port, **({"token": token} if token else {})}
    bus = _bus(mode, connect, listen)
    _stack_dumps_on_sigusr1()
    run_agent(ConsoleSupervisor(), ShellConfig(session=session, agent_id=id, seed=seed,
                                               config=cfg, bus=bus, lockstep=lockstep))


@app.command()
def record(
    session: Annotated[str, typer.Option(help="Session id: records `jisa/<session>/**`.")],
    out: Annotated[Path, typer.Option(help="MCAP file to write.")],
    metadata: Annotated[Path | None, typer.Option(help="JSON file for the session "
                                                  "metadata record.")] = None,
    stats: Annotated[Path | None, typer.Option(help="Write recorder statistics (JSON) "
                                               "here.")] = None,
    connect: Connect = None,
    listen: Listen = None,
    mode: Mode = "peer",
) -> None:
    """Record every event of a session to MCAP until SIGTERM/SIGINT."""
    _session_id(session)
    meta: dict[str, Any] = {}
    if metadata is not None:
        try:
            meta = json.loads(metadata.read_text())
        except OSError as exc:
            raise _fail(f"--metadata {metadata}: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise _fail(f"--metadata {metadata} is not JSON: {exc}") from None
        if not isinstance(meta, dict):
            raise _fail(f"--metadata {metadata} must hold a JSON object")
    _output_file(out, "--out", make_parent=True)  # the recorder makes its directory
    if stats is not None:
        _output_file(stats, "--stats")
    _stack_dumps_on_sigusr1()
    from recorder.node import Recorder, run_recorder

    st = run_recorder(Recorder(session, out, _bus(mode, connect, listen), metadata=meta,
                               stats_path=stats))
    typer.echo(json.dumps(st.to_json()), err=True)


@app.command()
def recover(
    broken: Annotated[Path, typer.Argument(help="An MCAP file whose writer died.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="The complete, indexed file to "
                                      "write.")],
) -> None:
    """Turn an unfinished MCAP file into a complete, indexed one."""
    from recorder.recover import recover as do_recover

    _recording(broken, note_truncation=False)
    if out.exists() and out.resolve() == broken.resolve():
        raise _fail("recover writes a new file: the output must differ from the input")
    _output_file(out, "-o")
    try:
        report = do_recover(broken, out)
    except ValueError as exc:
        raise _fail(str(exc)) from None
    state = ("was already complete" if report.was_complete
             else f"ended early ({report.stopped_at}); everything before the cut is kept")
    typer.echo(f"saved {report.messages} events on {report.channels} channels to {out}; "
               f"the input {state}")


@app.command()
def router(
    listen: Annotated[list[str] | None, typer.Option("--listen", help="Endpoint to listen on "
                                                     "(repeatable; default tcp/0.0.0.0:7447).")
                      ] = None,
) -> None:
    """Run a Zenoh router (zenoh-python in router mode) for multi-host sessions."""
    import signal
    import threading

    import zenoh

    from agents.runtime.bus import BusConfig, open_session

    endpoints = tuple(_endpoints(listen, "--listen") or ("tcp/0.0.0.0:7447",))
    try:
        z = open_session(BusConfig(mode="router", listen=endpoints))
    except zenoh.ZError as exc:
        reason = str(exc).split(" at /")[0]  # zenoh appends the Rust source location
        raise _fail(f"cannot listen on {', '.join(endpoints)}: {reason}") from None
    typer.echo(f"zenoh router listening on {', '.join(endpoints)}; Ctrl-C to stop", err=True)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    done.wait()
    z.close()


@app.command()
def replay(
    recording: Annotated[Path, typer.Argument(help="A session.mcap.")],
    verify: Annotated[bool, typer.Option("--verify", help="Re-run every agent's reducer on "
                                         "its recorded inputs and compare every output.")
                      ] = False,
    agent: Annotated[list[str] | None, typer.Option("--agent", help="Only these agents "
                                                    "(repeatable).")] = None,
    publish: Annotated[bool, typer.Option("--publish", help="Re-publish the recorded events "
                                          "on the bus, like rosbag play.")] = False,
    rate: Annotated[float, typer.Option(help="With --publish: speed factor over the recorded "
                                        "times (0 = as fast as possible).")] = 1.0,
    replace: Annotated[str | None, typer.Option(help="With --publish: drop this agent's "
                                                "recorded outputs and run a live instance "
                                                "against the recorded inputs.")] = None,
    session: Annotated[str | None, typer.Option(help="With --publish: session id to publish "
                                                "under (default `<recorded>-replay`).")] = None,
    connect: Connect = None,
    listen: Listen = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the report here.")
                        ] = None,
) -> None:
    """Deterministic replay of a recording: --verify compares byte for byte, --publish
    plays it back on the bus."""
    if verify == publish:
        raise _fail("say what to do: --verify or --publish")
    _recording(recording)
    if json_out is not None:
        _output_file(json_out, "--json")
    if verify:
        from recorder.replay_cli import run_verify

        raise typer.Exit(run_verify(recording, set(agent) if agent else None, json_out))
    from recorder.replay_publish import run_publish

    if rate < 0:
        raise _fail("--rate must be >= 0")
    if session is not None:
        _session_id(session)
    from bus_schema import BusSchemaError

    try:
        code = run_publish(recording, rate, replace, session, _bus("peer", connect, listen))
    except BusSchemaError as exc:
        raise _unreadable(recording, exc) from None
    raise typer.Exit(code)


@app.command()
def inspect(
    recording: Annotated[Path, typer.Argument(help="A session.mcap.")],
    at: Annotated[float | None, typer.Option(help="Fold the session up to this simulated "
                                             "time (seconds; default: the end).")] = None,
    out: Annotated[Path | None, typer.Option(help="Write the state (PNG images, JSON "
                                             "summary) to this directory.")] = None,
) -> None:
    """Print what a recording contains; with --out, write the state at --at."""
    from recorder.replay_cli import run_inspect

    _recording(recording)
    if at is not None and not at >= 0:
        raise _fail(f"--at must be >= 0 (simulated seconds), not {at:g}")
    if out is not None:
        _output_dir(out, "--out")
    raise typer.Exit(run_inspect(recording, at, out))


@app.command()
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
    connect: Connect = None,
    mode: Mode = "peer",
) -> None:
    """Convert a recording to a Rerun file with a saved blueprint (open it with
    `rerun FILE.rrd`), or with --live project a running session as it happens."""
    import time

    if out is not None and out.suffix != ".rrd":
        raise _fail("the output file must end in .rrd")
    if out is not None:
        _output_file(out, "-o")
    if live is not None:
        from viewer.live import run_live

        if recording is not None:
            raise _fail("--live projects the bus: give no recording")
        if out is None and url is None and not spawn:
            raise _fail("--live needs somewhere to go: -o FILE.rrd, --url or --spawn")
        _session_id(live, "--live")
        n = run_live(live, _bus(mode, connect, None), out, url, spawn)
        typer.echo(f"{n} events projected live", err=True)
        return
    from viewer.rrd import convert

    if recording is None:
        raise _fail("give a recording (SESSION.mcap) and -o FILE.rrd, or --live SESSION")
    if out is None:
        raise _fail("give -o FILE.rrd")
    _recording(recording)
    from bus_schema import BusSchemaError

    t = time.perf_counter()
    try:
        n = convert(recording, out)
    except BusSchemaError as exc:
        out.unlink(missing_ok=True)
        raise _unreadable(recording, exc) from None
    typer.echo(f"{n} events projected to {out} in {time.perf_counter() - t:.1f} s")


@bench_app.command("bus")
def bench_bus(
    events: Annotated[int, typer.Option(help="Events to publish in total.")] = 100_000,
    publishers: Annotated[int, typer.Option(help="Publisher processes.")] = 3,
    size: Annotated[int, typer.Option(help="Approximate bytes per event.")] = 200,
    rtt_samples: Annotated[int, typer.Option(help="help.request round trips to time.")] = 500,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the figures here.")
                        ] = None,
    out: Annotated[Path | None, typer.Option(help="Directory for the MCAP (default a "
                                             "runs/ folder).")] = None,
) -> None:
    """Throughput and round trip of the bus with P publisher processes, the recorder and
    an echo responder, each its own process."""
    from coordinator.bench_bus import print_table, run_bench

    if events < 1 or publishers < 1 or size < 16 or rtt_samples < 0:
        raise _fail("need --events >= 1, --publishers >= 1, --size >= 16, --rtt-samples >= 0")
    if json_out is not None:
        _output_file(json_out, "--json")
    if out is not None:
        _output_dir(out, "--out")
    result = run_bench(events, publishers, size, rtt_samples, out)
    print_table(result)
    if json_out:
        json_out.write_text(json.dumps(result, indent=2))


@app.command("bench-publisher", hidden=True)
def bench_publisher(
    session: Annotated[str, typer.Option()],
    id: Annotated[str, typer.Option("--id")],
    events: Annotated[int, typer.Option()],
    size: Annotated[int, typer.Option()],
    connect: Connect = None,
) -> None:
    """(internal) One publisher process of `jisa bench bus`."""
    from coordinator.bench_bus import publisher_main

    publisher_main(session, id, events, size, _bus("peer", connect, None))


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)


if __name__ == "__main__":
    main()
