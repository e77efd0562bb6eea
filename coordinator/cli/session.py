"""`jisa launch`, `agent`, `console`, `record` and `router`: the commands that run a
session or one of its processes. Heavy imports stay inside the commands so that
`jisa --help` stays fast."""

from __future__ import annotations

import json
import shlex
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from coordinator.cli.common import (
    Connect,
    Listen,
    Mode,
    ZenohConfig,
    bus_config,
    bus_failure,
    check_endpoints,
    fail,
    output_dir,
    output_file,
    session_id_option,
)

if TYPE_CHECKING:
    from agents.runtime.resume import History, ResumePoint
    from coordinator.session.plan import Scenario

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


def _log_scenario(name: str, log: Path | None, scans: int | None, supervisor: str,
                  topics: tuple[str | None, str | None, str | None] = (None, None, None),
                  ) -> tuple[Scenario, tuple[str, ...]]:
    """`--scenario slam-log[-autonomous] --log PATH`: the log read and checked now, so
    that a bad one is one line and exit 2 before any process starts, and what the
    reader of a bag did that matters (dropped scans, a zero laser offset), for the
    launch to say once nothing else refuses. `topics`: a bag's scan, odometry and
    ground-truth topics (None: the defaults)."""
    from rich.console import Console

    from coordinator.session.slam_log_scenarios import (
        LOG_SCENARIOS,
        LogError,
        read_log,
        slam_log_scenario,
    )

    if name not in LOG_SCENARIOS:
        raise fail(f"--log and --log-scans are for {' and '.join(LOG_SCENARIOS)}, not "
                   f"--scenario {name}")
    if log is None:
        raise fail(f"--scenario {name} plays a recorded log: give --log PATH")
    if scans is not None and scans < 2:
        raise fail(f"--log-scans must be at least 2, not {scans}")
    for flag, value in zip(("--scan-topic", "--odom-topic", "--truth-topic"), topics,
                           strict=True):
        if value is not None and not value.strip():
            raise fail(f"{flag} must name a topic")
    try:
        with Console(stderr=True).status(f"reading {log.name}"):  # a spinner on a terminal
            read = read_log(log, *topics)
        sc = slam_log_scenario(LOG_SCENARIOS[name], log, scans,
                               simulated_supervisor=supervisor == "sim", read=read)
    except LogError as exc:
        raise fail(str(exc)) from None
    return sc, read.notes


def _with_robot_options(sc: Scenario, items: Sequence[str]) -> Scenario:
    """`--robot KEY=VALUE`: the scenario's SLAM robot with these config keys
    (`slam_experiment.robot_options`), checked by building the robot's state now, so
    that a bad key or value is one line before any process starts."""
    import dataclasses

    from agents.robot.agent import RobotAgent
    from coordinator.session.slam_experiment import robot_options, with_robot_options

    if not any(a.kind == "robot" for a in sc.agents):
        raise fail(f"--robot: the scenario {sc.name!r} has no SLAM robot")
    try:
        options = robot_options(items)
    except ValueError as exc:
        raise fail(str(exc)) from None
    plans = []
    for plan in sc.agents:
        if plan.kind == "robot":
            config = with_robot_options(plan.config, options)
            try:
                RobotAgent().init(plan.agent_id, config, 0)
            except (ValueError, TypeError, KeyError) as exc:
                raise fail(f"--robot: {' '.join(str(exc).split())}") from None
            plan = dataclasses.replace(plan, config=config)
        plans.append(plan)
    return dataclasses.replace(sc, agents=tuple(plans))


def _with_sim_supervisor(sc: Scenario, items: Sequence[str]) -> Scenario:
    """`--sim-supervisor KEY=VALUE`: the scenario's simulated SLAM supervisor with these
    keys of its behaviour (`agents.supervisor.slam_sim.BEHAVIOUR_KEYS`), each checked
    before any process starts."""
    import dataclasses

    from coordinator.session.slam_experiment import supervisor_options

    if not any(a.kind == "slam-supervisor" for a in sc.agents):
        raise fail(f"--sim-supervisor: the scenario {sc.name!r} has no simulated SLAM "
                   "supervisor")
    try:
        options = supervisor_options(items, "--sim-supervisor")
    except ValueError as exc:
        raise fail(str(exc)) from None
    return dataclasses.replace(sc, agents=tuple(
        dataclasses.replace(a, config={**a.config, **options})
        if a.kind == "slam-supervisor" else a for a in sc.agents))


def launch(
    scenario: Annotated[str, typer.Option(help="Scenario name (default full; see --list).")
                        ] = "",
    out: Annotated[Path | None, typer.Option("-o", "--out", help="Output directory "
                                             "(default runs/`<session-id>`).")] = None,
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
    print_summary: Annotated[bool, typer.Option(
        "--print-summary", help="Also print the summary (without its bulky parts) as JSON; "
        "it is always in DIR/summary.json.")] = False,
    profile: Annotated[Path | None, typer.Option(
        help="A supervisor's answer profile (JSON): the puzzle agents and the robot start "
        "from what it says of the supervisor's answers and learn on (they ask less of a "
        "person whose answers seldom change anything); written back, updated, at the end "
        "(created if missing).")] = None,
    mode: Annotated[str | None, typer.Option(
        help="Puzzle scenarios: autonomous (no requests), sc (the supervisor answers "
        "requests) or jisa (requests and interventions); default the scenario's.")] = None,
    secure: Annotated[bool, typer.Option(
        "--secure", help="Authenticate every process and enforce who may publish what (the "
        "session's own router; not with --router).")] = False,
    zenoh_config: ZenohConfig = None,
    restart_budget: Annotated[int | None, typer.Option(
        min=0, help="Restarts per agent when its process dies: the new process rebuilds "
        "its state from the recording and the session goes on as if nothing happened "
        "(0: a death ends the session); default the scenario's (3).")] = None,
    place: Annotated[list[str] | None, typer.Option(
        "--place", metavar="PROCESS=COMMAND", help="Start PROCESS (an agent id, or "
        "recorder) under COMMAND, e.g. --place robot='ssh robot1' or "
        "--place robot='ip netns exec robot1' (repeatable); it must reach the bus "
        "itself, as with --router.")] = None,
    log: Annotated[Path | None, typer.Option(
        help="slam-log and slam-log-autonomous: the recorded laser log the world plays, a "
        "CARMEN log (plain or .gz) or a ROS 2 or ROS 1 bag (topics: --scan-topic, --odom-topic, "
        "--truth-topic). A corrected CARMEN log's poses, or a bag's ground-truth topic, are "
        "the reference the simulated supervisor answers from (a corrected log's odometry "
        "is synthesised with jisa slam run's noise model, drawn from --seed); a log "
        "without them runs autonomous or with --supervisor console.")] = None,
    log_scans: Annotated[int | None, typer.Option(
        help="With --log: play only the log's first N scans (at least 2).")] = None,
    robot: Annotated[list[str] | None, typer.Option(
        "--robot", metavar="KEY=VALUE",
        help="SLAM scenarios: a robot config key, its value as JSON (repeatable), e.g. "
             "degenerate_travel_m=15 (also ask for the pose after 15 m of degenerate scan "
             "matches), r_th=0.5 (the N_eff threshold), particles=50, "
             "filter='{\"graze_margin\": 1}' (SlamConfig fields); see docs/slam-jisa.md."
        )] = None,
    sim_supervisor: Annotated[list[str] | None, typer.Option(
        "--sim-supervisor", metavar="KEY=VALUE",
        help="SLAM scenarios: a key of the simulated supervisor's behaviour, its value as "
             "JSON (repeatable), e.g. judge='\"aligned\"' (judge the robot's pose in its "
             "own best-fit frame, not the world's), pose_check_s=0 (no unasked "
             "corrections), correction_error_deg=0.2; see docs/slam-jisa.md."
        )] = None,
    scan_topic: Annotated[str | None, typer.Option(
        help="With --log BAG: the sensor_msgs/msg/LaserScan topic (default /scan).")] = None,
    odom_topic: Annotated[str | None, typer.Option(
        help="With --log BAG: the nav_msgs/msg/Odometry topic, or a tf2_msgs/msg/TFMessage "
             "topic such as /tf (default /odom; /tf when the bag has no /odom).")] = None,
    truth_topic: Annotated[str | None, typer.Option(
        help="With --log BAG: a ground-truth topic (nav_msgs/msg/Odometry or "
             "geometry_msgs/msg/PoseStamped), the simulated supervisor's answers and the "
             "ATE with and without JISA.")] = None,
) -> None:
    """Run a full multi-process session: recorder, coordinator and agents as separate
    processes on Zenoh; leaves DIR/session.mcap and DIR/summary.json.

    `jisa launch --scenario puzzle --image A.jpg --image B.png --mode sc` runs a puzzle
    agent per image, the coordinator, the simulated supervisor and the recorder."""
    from coordinator.session.launcher import Launcher, default_session_id
    from coordinator.session.scenarios import DEFAULT_SCENARIO, SCENARIOS, get_scenario

    if list_scenarios:
        width = max(len(n) for n in SCENARIOS)
        from coordinator.session.slam_log_scenarios import DESCRIPTIONS

        for name in sorted(SCENARIOS):
            sc = SCENARIOS[name]()
            default = " (default)" if name == DEFAULT_SCENARIO else ""
            typer.echo(f"{name:{width}s}  {sc.description}{default}")
        for name, text in DESCRIPTIONS.items():
            typer.echo(f"{name:{width}s}  {text}")
        return
    name = scenario or ("slam-log" if log is not None else DEFAULT_SCENARIO)
    if supervisor not in ("sim", "console"):
        raise fail(f"--supervisor must be sim or console, not {supervisor!r}")
    if supervisor == "console" and rate is None:
        rate = 1.0  # a person answers in real time
    topics = (scan_topic, odom_topic, truth_topic)
    notes: tuple[str, ...] = ()
    if log is None and any(t is not None for t in topics):
        raise fail("--scan-topic, --odom-topic and --truth-topic are for --log BAG (a ROS 2 "
                   "bag)")
    if log is not None or log_scans is not None:
        sc, notes = _log_scenario(name, log, log_scans, supervisor, topics)
    else:
        try:
            sc = get_scenario(name)
        except KeyError as exc:
            raise fail(str(exc.args[0])) from None
    if image or agents is not None or mode is not None:
        from coordinator.session.scenarios import scenario_with_puzzles

        try:
            sc = scenario_with_puzzles(name, image, agents, mode)
        except ValueError as exc:
            raise fail(str(exc)) from None
    sc = sc.with_overrides(sim_seconds, rate)
    if robot:
        sc = _with_robot_options(sc, robot)
    if sim_supervisor:
        if supervisor != "sim":
            raise fail("--sim-supervisor sets the simulated supervisor: not with "
                       f"--supervisor {supervisor}")
        sc = _with_sim_supervisor(sc, sim_supervisor)
    if profile is not None and any(a.config.get("learn_from_answers") is False
                                   for a in sc.agents):
        raise fail("--profile makes the agents learn from the answers: it contradicts "
                   "learn_from_answers=false")
    if supervisor == "console":
        import dataclasses

        if not any(a.agent_id == "supervisor" for a in sc.agents):
            raise fail(f"scenario {name!r} has no agent 'supervisor' for the console")
        sc = dataclasses.replace(sc, agents=tuple(
            dataclasses.replace(a, kind="console", config={}) if a.agent_id == "supervisor"
            else a for a in sc.agents))
    if seed < 0:
        raise fail("--seed must be >= 0")
    if router is not None:
        check_endpoints([router], "--router")
    if sim_seconds is not None and not sim_seconds > 0:
        raise fail(f"--sim-seconds must be > 0, not {sim_seconds:g}")
    if rate is not None and not rate >= 0:
        raise fail(f"--rate must be >= 0 (0 = as fast as possible), not {rate:g}")
    if session_id is not None:
        sid = session_id_option(session_id, "--session-id")
    else:
        from agents.runtime.envelope_names import validate_session_id

        # named after the scenario that runs (with --mode, e.g. puzzle-sc)
        sid = default_session_id(sc.name, seed)
        try:
            validate_session_id(sid)
        except ValueError:
            raise fail("the session id made from the scenario and --seed is too long: "
                        "give a shorter one with --session-id") from None
    out_dir = out or Path("runs") / sid
    output_dir(out_dir, "--out")
    start = None
    if profile is not None:
        from agents.interaction.profile import ProfileError
        from coordinator.session.profiles import start_profile, with_profile

        try:
            start = start_profile(profile)
        except ProfileError as exc:
            raise fail(f"--profile {exc}") from None
        output_file(profile, "--profile")
        sc = with_profile(sc, start)
    _sigterm_interrupts()
    live = None
    if rerun:
        live = ["--url", rerun_url] if rerun_url else ["--spawn"]
    if supervisor == "console":
        from agents.supervisor.console.server import echo_url_from_log

        echo_url_from_log(out_dir / "logs" / "supervisor.log")
    from agents.runtime.logs import also_to_file
    from coordinator.session.launcher import LaunchError

    placement: dict[str, list[str]] = {}
    for item in place or []:
        name, eq, command = item.partition("=")
        if not eq or not name or not shlex.split(command):
            raise fail(f"--place {item!r}: give PROCESS=COMMAND, e.g. robot='ssh robot1'")
        placement[name] = shlex.split(command)
    for note in notes:  # said once nothing refuses: a refusal stays one line
        typer.secho(f"note: {note}", fg="yellow", err=True)
    try:
        with also_to_file(out_dir / "logs" / "launcher.log"):
            result = Launcher(sc, seed, out_dir, sid, router=router, live_view=live,
                              secure=secure, zenoh_config=zenoh_config,
                              restart_budget=restart_budget, placement=placement).run()
    except LaunchError as exc:
        typer.echo("", err=True)  # off a terminal the live box ends without a newline
        raise fail(str(exc)) from None
    s = result.summary
    if profile is not None and start is not None and (out_dir / "session.mcap").exists():
        from bus_schema import BusSchemaError
        from coordinator.session.profiles import write_learned

        try:
            learned = write_learned(out_dir / "session.mcap", start, profile)
        except OSError as exc:
            raise fail(f"--profile {profile}: cannot write it ({exc.strerror})", code=1) \
                from None
        except BusSchemaError as exc:
            raise fail(f"--profile {profile} not updated: the recording cannot be read "
                       f"whole ({exc})", code=1) from None
        s["profile"] = {"file": str(profile),
                        "answers": {t: round(v.asked, 3) for t, v in learned.tasks.items()}}
    if rrd and (out_dir / "session.mcap").exists():
        from viewer.rrd import convert

        convert(out_dir / "session.mcap", out_dir / "session.rrd")
        s["rrd"] = str(out_dir / "session.rrd")
    if print_summary:
        typer.echo(json.dumps(_brief(s), indent=2))
    typer.echo(_verdict(s, out_dir, result.ok, result.reason))
    if not result.ok:
        raise fail(f"session failed: {result.reason}", code=1)


def _slam_verdict(slam: dict[str, Any]) -> str:
    """The SLAM part of the verdict: on a simulated world, success and the global map's
    F1 (against the whole floor plan, and over the area the map covers); on a recorded
    log (no floor plan, so no map F1), its ATE (with JISA, against the robot alone on
    the same log), or that it has no reference to judge by, and the requests."""
    said = f"SLAM {'success' if slam['success'] else 'not a success'}"
    world = slam.get("anchored_rmse_m")
    in_world = f" ({world} m in the world's frame)" if world is not None else ""
    log = slam.get("log")
    if not isinstance(log, dict):
        mapped = slam.get("global_map_f1_mapped")
        covered = f" ({mapped} over the area it covers)" if mapped is not None else ""
        return (f"{said}, global map F1 {slam.get('global_map_f1')}{covered}, "
                f"ATE {slam.get('ate_rmse_m')} m{in_world}")
    asked = sum((slam.get("requests") or {}).values())
    ate, auto = slam.get("ate_rmse_m"), slam.get("autonomous")
    if ate is None:  # a raw log, or a bag without a truth topic: nothing to judge by
        return (f"SLAM on {log.get('source')} (no reference trajectory: no ATE), "
                f"{asked} requests")
    if not isinstance(auto, dict):  # an autonomous session: the robot alone
        return f"{said} on {log.get('source')}: ATE {ate} m{in_world}, the robot alone"
    alone = auto.get("anchored_rmse_m")
    both = (f" (in the world's frame {world} / {alone} m)"
            if world is not None and alone is not None else "")
    return (f"{said} on {log.get('source')}: ATE {ate} m with JISA, "
            f"{auto.get('ate_rmse_m')} m alone{both}, {asked} requests")


def _verdict(s: dict[str, Any], out_dir: Path, ok: bool, reason: str) -> str:
    """The end of `jisa launch`: one line that says how it went, the headline figures,
    and the next commands."""
    parts = [f"\n{'ok' if ok else 'FAILED'}: {s.get('scenario', 'session')} ({reason}) in "
             f"{s.get('wall_seconds', 0):.1f} s"]
    puzzle = s.get("puzzle")  # each application's block (docs/summary.md)
    if isinstance(puzzle, dict) and puzzle.get("puzzles"):
        rows = puzzle["puzzles"].values()
        direct = [r["direct"] for r in rows if r.get("direct") is not None]
        parts.append(f"puzzles {len(direct)}/{len(rows)} solved, "
                     + (f"{100 * sum(direct) / len(direct):.1f} % direct, " if direct else "")
                     + f"{sum(r['requests'] for r in rows)} requests")
    slam = s.get("slam")
    if isinstance(slam, dict) and "success" in slam:
        parts.append(_slam_verdict(slam))
    load = s.get("load")
    if isinstance(load, dict) and "samples_total" in load:
        parts.append(f"load {load['samples_total']} samples, {load['answered']}/"
                     f"{load['requests']} requests answered")
    mcap = out_dir / "session.mcap"
    return "; ".join(parts) + (
        f"\nsummary: {out_dir / 'summary.json'}\nnext:\n"
        f"  jisa replay {mcap} --verify\n"
        f"  jisa inspect {mcap} --out {out_dir / 'state'}\n"
        f"  jisa view {mcap} -o {out_dir / 'session.rrd'}   "
        "(then: rerun --web-viewer FILE.rrd, or rerun rrd verify FILE.rrd)")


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
    zenoh_config: ZenohConfig = None,
    resume: Annotated[Path | None, typer.Option(
        help="A restart: the resume point (JSON) the launcher wrote. The agent rebuilds "
        "its state from the session's recording and goes on where the process it "
        "replaces stopped (lockstep sessions).")] = None,
) -> None:
    """Run one agent against a bus (local peers or a remote router)."""
    from agents.runtime.catalog import UnknownAgentKind, make_reducer
    from agents.runtime.envelope_names import validate_agent_id
    from agents.runtime.shell import ShellConfig, run_agent

    session_id_option(session)
    try:
        validate_agent_id(id)
        cfg = json.loads(config)
        if not isinstance(cfg, dict):
            raise ValueError("--config must be a JSON object")
        reducer = make_reducer(kind)
    except (ValueError, UnknownAgentKind) as exc:
        raise fail(str(exc)) from None
    if not heartbeat_s > 0:
        raise fail(f"--heartbeat-s must be > 0, not {heartbeat_s:g}")
    bus = bus_config(mode, connect, listen, zenoh_config)
    from zenoh import ZError

    from agents.runtime.resume import ResumeError, ResumePoint

    point = None
    if resume is not None:
        if not lockstep:
            raise fail("--resume needs --lockstep: only a lockstep agent's state is the "
                       "fold of its recorded inputs whatever their order of arrival")
        try:
            point = ResumePoint.read(resume)
        except ResumeError as exc:
            raise fail(str(exc)) from None
    _stack_dumps_on_sigusr1()
    from agents.runtime.logs import name_process

    name_process(id)
    try:
        run_agent(reducer, ShellConfig(
            session=session, agent_id=id, seed=seed, config=cfg, bus=bus,
            heartbeat_s=heartbeat_s, lockstep=lockstep, resume=point,
            read_history=None if point is None else _history_reader(id)))
    except ResumeError as exc:
        raise fail(str(exc)) from None
    except ZError as exc:
        raise bus_failure(exc, bus) from None


def _history_reader(agent_id: str) -> Callable[[ResumePoint, Sequence[str]], History]:
    from recorder.history import read_history

    def read(point: ResumePoint, keys: Sequence[str]) -> History:
        return read_history(point, agent_id, keys)

    return read


def console(
    session: Annotated[str, typer.Option(help="Session id.")],
    id: Annotated[str, typer.Option("--id", help="Agent id: one of the coordinator's "
                                    "supervisors.")] = "supervisor",
    host: Annotated[str, typer.Option(help="Address of the web page: loopback serves HTTP; "
                                      "any other (e.g. 0.0.0.0) HTTPS with a self-signed "
                                      "certificate whose SHA-256 fingerprint is printed "
                                      "with the URL.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port of the web page (0: a free port).")] = 0,
    token: Annotated[str, typer.Option(help="Token the URL must carry (default: a random "
                                       "one, printed in the URL).")] = "",
    allow_host: Annotated[list[str] | None, typer.Option(
        "--allow-host", help="Another name the page is reached by (e.g. a DNS alias of "
        "this machine); repeatable. Requests naming any other host are refused.")] = None,
    seed: Annotated[int, typer.Option(help="The agent's seed.")] = 0,
    connect: Connect = None,
    listen: Listen = None,
    mode: Mode = "peer",
    lockstep: Annotated[bool, typer.Option("--lockstep", help="Consume inputs at the clock "
                                           "source's rounds (sessions of jisa launch).")
                        ] = False,
    zenoh_config: ZenohConfig = None,
) -> None:
    """A supervisor agent whose decisions come from a person: serves the supervisor
    console web page and prints its URL (with the session's token, and off loopback
    the certificate's fingerprint)."""
    from agents.runtime.envelope_names import validate_agent_id
    from agents.runtime.shell import ShellConfig, run_agent
    from agents.supervisor.console.reducer import ConsoleSupervisor

    session_id_option(session)
    try:
        validate_agent_id(id)
    except ValueError as exc:
        raise fail(str(exc)) from None
    if not 0 <= port <= 65535:
        raise fail(f"--port must be 0-65535 (0: a free port), not {port}")
    if token and not token.isascii():
        raise fail("--token must be ASCII")
    if port:
        import socket

        try:  # the web server would find out only after joining the bus, as a traceback
            with socket.create_server((host, port)):
                pass
        except OSError as exc:
            raise fail(f"cannot serve the console on {host}:{port}: {exc.strerror}") from None
    cfg: dict[str, Any] = {"host": host, "port": port, **({"token": token} if token else {})}
    if allow_host:
        cfg["hosts"] = list(allow_host)
    bus = bus_config(mode, connect, listen, zenoh_config)
    _stack_dumps_on_sigusr1()
    run_agent(ConsoleSupervisor(), ShellConfig(session=session, agent_id=id, seed=seed,
                                               config=cfg, bus=bus, lockstep=lockstep))


def record(
    session: Annotated[str, typer.Option(help="Session id: records `jisa/<session>/**`.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="MCAP file to write.")],
    metadata: Annotated[Path | None, typer.Option(help="JSON file for the session "
                                                  "metadata record.")] = None,
    stats: Annotated[Path | None, typer.Option(help="Write recorder statistics (JSON) "
                                               "here.")] = None,
    connect: Connect = None,
    listen: Listen = None,
    mode: Mode = "peer",
    zenoh_config: ZenohConfig = None,
    previous: Annotated[list[Path] | None, typer.Option(
        "--previous", help="A restart (the launcher's): a recording of this session a "
        "recorder that died wrote, carried on into --out first (repeatable, oldest "
        "first).")] = None,
    backfill: Annotated[Path | None, typer.Option(
        help="A restart (the launcher's): the events the dead recorder had not flushed, "
        "as the launcher kept them; it writes the file once the recorder listens.")
    ] = None,
) -> None:
    """Record every event of a session to MCAP until SIGTERM/SIGINT."""
    session_id_option(session)
    meta: dict[str, Any] = {}
    if metadata is not None:
        try:
            meta = json.loads(metadata.read_text())
        except OSError as exc:
            raise fail(f"--metadata {metadata}: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise fail(f"--metadata {metadata} is not JSON: {exc}") from None
        if not isinstance(meta, dict):
            raise fail(f"--metadata {metadata} must hold a JSON object")
    output_file(out, "--out", make_parent=True)  # the recorder makes its directory
    if stats is not None:
        output_file(stats, "--stats")
    _stack_dumps_on_sigusr1()
    from recorder.node import Recorder, run_recorder

    for p in previous or []:
        if not p.is_file():
            raise fail(f"--previous {p}: no such file (a recording to carry on)")
    from zenoh import ZError

    from recorder.continuation import ContinuationError

    rec_bus = bus_config(mode, connect, listen, zenoh_config)
    try:
        st = run_recorder(Recorder(
            session, out, rec_bus, metadata=meta,
            stats_path=stats, previous=tuple(previous or ()), backfill=backfill))
    except ContinuationError as exc:
        raise fail(str(exc)) from None
    except ZError as exc:
        raise bus_failure(exc, rec_bus) from None
    typer.echo(json.dumps(st.to_json()), err=True)
    if st.error:
        raise fail(st.error, code=1)


ROUTER_LISTEN = "tcp/127.0.0.1:7447"
"""Where `jisa router` listens unless told: loopback only."""


def router(
    listen: Annotated[list[str] | None, typer.Option(
        "--listen", help=f"Endpoint to listen on (repeatable; default {ROUTER_LISTEN}, this "
        "machine only). For other machines to connect, listen beyond loopback, e.g. "
        "--listen tcp/0.0.0.0:7447 (every interface) or tcp/ADDRESS:7447; the bus is "
        "neither authenticated nor encrypted, so only on a network you trust.")] = None,
    zenoh_config: ZenohConfig = None,
) -> None:
    """Run a Zenoh router (zenoh-python in router mode) for multi-host sessions. It
    listens on loopback unless --listen says otherwise: for other machines' processes to
    connect, give it an endpoint beyond loopback (`--listen tcp/0.0.0.0:7447`)."""
    import signal
    import threading

    import zenoh

    from agents.runtime.bus import open_session

    endpoints = tuple(check_endpoints(listen, "--listen") or (ROUTER_LISTEN,))
    try:
        z = open_session(bus_config("router", None, list(endpoints), zenoh_config,
                                    router=True))
    except zenoh.ZError as exc:
        reason = str(exc).split(" at /")[0]  # zenoh appends the Rust source location
        raise fail(f"cannot listen on {', '.join(endpoints)}: {reason}") from None
    typer.echo(f"zenoh router listening on {', '.join(endpoints)}; Ctrl-C to stop", err=True)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())
    done.wait()
    z.close()
