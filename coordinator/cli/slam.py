"""``jisa slam run`` and ``jisa bench slam``: the SLAM filter on logs and scenarios.

Heavy imports stay inside the commands so that ``jisa --help`` stays fast.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path
from typing import Annotated, Any

import typer

from coordinator.cli.common import (
    Cluster,
    check_cluster,
    fail,
    output_file,
    sweep_failed,
    write_json,
)

app = typer.Typer(no_args_is_help=True, rich_markup_mode="markdown",
                  help="Robot SLAM: GMapping-style RBPF on logs and "
                  "simulated worlds.")

FREIBURG = "freiburg-101-corrected.log.gz"


def _check_output(path: Path, flag: str, image: bool = False) -> None:
    """Refuse an output that cannot be written before the run, not after it."""
    if image and not path.is_dir():
        import cv2

        if not cv2.haveImageWriter(str(path)):
            raise fail(f"{flag} {path}: no image format for the extension "
                        f"{path.suffix or '(none)'}; use .png")
    output_file(path, flag, make_parent=True)


# The filter flags of `slam run` and `bench slam` (every run of a benchmark alike).
TwoStage = Annotated[bool, typer.Option(
    "--two-stage/--single-stage",
    help="weight each particle at the climb with the free-cell test, then keep the pose "
         "of a second, finer climb without it (the default: that test pulls the pose "
         "back; about half the error on the shared office log); --single-stage is the "
         "filter of earlier rounds")]
MotionPrior = Annotated[bool, typer.Option(
    "--motion-prior/--no-motion-prior",
    help="start each climb from the odometry's prediction as well as from the drawn "
         "pose, and fuse the match with the motion prior where the scan leaves it flat "
         "(the default; docs/slam.md); --no-motion-prior with --no-fixed-beams is the "
         "filter of the two-stage round")]
FixedBeams = Annotated[bool, typer.Option(
    "--fixed-beams/--no-fixed-beams",
    help="with --no-from-start: the second climb scores only the beams that find an "
         "occupied cell where the first one ended (the default); --no-fixed-beams scores "
         "every beam, as the motion-prior round did")]
FromStart = Annotated[bool, typer.Option(
    "--from-start/--no-from-start",
    help="the second climb (the pose's) starts where the first did, with its steps "
         "(the default; docs/slam.md); --no-from-start climbs on from the first "
         "climb's end, as the wide-normal round and every round before did (their "
         "flags need it too)")]
BetweenPrior = Annotated[bool, typer.Option(
    "--between-prior/--no-between-prior",
    help="a full update's motion prior starts from the last scan matched between "
         "full updates (the default; docs/slam.md); --no-between-prior starts it from "
         "the last full update, as the fixed-beam round did")]
LineRefine = Annotated[bool, typer.Option(
    "--line-refine/--no-line-refine",
    help="refine every match by Gauss-Newton along the scan's own surface normals and "
         "fuse it with the motion prior by that refinement's information (the default; "
         "docs/slam.md); --no-line-refine is the between-scan prior round's filter")]


@app.command("run")
def run(
    log: Annotated[Path | None, typer.Argument(
        help="CARMEN log (plain or .gz), or a ROS bag: a rosbag2 directory (with "
             "metadata.yaml), a single .mcap or .db3 file (also zstd-compressed, "
             ".mcap.zstd), or a ROS 1 .bag file")] = None,
    scenario: Annotated[str | None, typer.Option(
        help="simulated world: arena | loop | corridors | corridors-cw (the corridors "
             "driven clockwise) | offices (a floor of small rooms)")] = None,
    particles: Annotated[int, typer.Option(min=1, max=2000, help="particles of the filter")
                         ] = 30,
    laser_range: Annotated[str | None, typer.Option(
        help="paper's laser range set A|B|C (default: C on scenarios, GMapping's 80 m on logs)",
    )] = None,
    seed: Annotated[int, typer.Option(help="filter seed (and simulation seed)")] = 0,
    noise_seed: Annotated[int, typer.Option(help="seed of synthesised odometry (logs)")] = 0,
    max_scans: Annotated[int | None, typer.Option(min=1, help="stop after this many scans")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="write the figures here")] = None,
    map_png: Annotated[Path | None, typer.Option("-o", "--out", "--map",
                                                 help="write the map as PNG")] = None,
    map_out: Annotated[Path | None, typer.Option(
        "--map-out", help="write the robot's map into this directory as nav2 map_server's "
                          "map.pgm + map.yaml")] = None,
    scan_topic: Annotated[str | None, typer.Option(
        help="ROS bag: the sensor_msgs/msg/LaserScan topic (default /scan)")] = None,
    odom_topic: Annotated[str | None, typer.Option(
        help="ROS bag: the nav_msgs/msg/Odometry topic, or a tf2_msgs/msg/TFMessage "
             "topic such as /tf (its odom -> base transforms), matched to each scan by "
             "time (default /odom; /tf when the bag has no /odom); the laser's offset "
             "from the base comes from /tf_static")] = None,
    truth_topic: Annotated[str | None, typer.Option(
        help="ROS bag: a ground-truth topic (nav_msgs/msg/Odometry or "
             "geometry_msgs/msg/PoseStamped); with it the figures hold ATE and RPE")] = None,
    climb_free_test: Annotated[bool, typer.Option(
        help="the free-cell test also in the scan matcher's hill climb (the default); "
             "without it short-range scanners in bare corridors drift (docs/slam.md); "
             "--no-climb-free-test also turns the second climb of --two-stage off, "
             "as it only refines a climb made with the test")] = True,
    two_stage: TwoStage = True,
    motion_prior: MotionPrior = True,
    fixed_beams: FixedBeams = True,
    between_prior: BetweenPrior = True,
    line_refine: LineRefine = True,
    from_start: FromStart = True,
    degenerate_ratio: Annotated[float, typer.Option(
        min=0.0, help="along a direction where a match's information is below this "
                      "fraction of the strongest direction's (a long corridor's length), "
                      "trust the motion prior, not the scan match; 0 (the default) trusts "
                      "the match everywhere; needs --no-weak-search, whose search it "
                      "stood in for (0.05: docs/results/slam-corridors.md)")] = 0.0,
    weak_search: Annotated[bool, typer.Option(
        help="along the direction a match pins least (a corridor's length), search the "
             "motion prior's window with the beams that face it and take the scan's "
             "information there from that search (the default: it fixes long "
             "corridors, docs/results/slam-corridors-round-two.md); --no-weak-search "
             "trusts the line refinement's information in every direction, as "
             "before")] = True,
    climb_beam_spacing: Annotated[float, typer.Option(
        min=0.0, help="degrees: the hill climbs score one beam per this much of the "
                      "scan (1: every second beam of a 0.5-degree scanner, full updates "
                      "x1.44 faster on a 360-beam log); the weight, the line refinement "
                      "and the search still take every beam. 0 (the default): every beam "
                      "(docs/results/slam-climb-beams.md)")] = 0.0,
    graze_margin: Annotated[float, typer.Option(
        min=0.0, help="cells: a beam meeting its wall at a grazing angle stops clearing "
                      "this many cells times the angle's cotangent before its end, and "
                      "the free-cell test looks that far back (1: removes the corridors' "
                      "pull in a map from the true poses, but not their drift). 0 (the "
                      "default): every beam clears to its end, as GMapping's "
                      "(docs/results/slam-grazing.md)")] = 0.0,
    log_kind: Annotated[str, typer.Option(
        help="auto | corrected | raw. A corrected log's poses are the ground truth and "
             "its odometry is synthesised from them (--noise-seed); a raw log's odometry "
             "is used as logged, with no ground truth. auto: corrected when every scan's "
             "odometry field equals its pose field (FLASER logs; a ROBOTLASER1 log whose "
             "laser pose is offset from the robot pose reads as raw: say corrected)")
    ] = "auto",
) -> None:
    """Run the filter on a CARMEN LOG, a ROS bag (ROS 2 or ROS 1) or a simulated
    --scenario and print its figures."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from agents.sim.carmen import CarmenFormatError
    from agents.sim.rosbag import BAG_FORMS, RosbagError, RosbagLog, is_rosbag
    from coordinator.session import slam_experiment as experiment

    if (log is None) == (scenario is None):
        raise fail("give either a LOG file or --scenario NAME (not both)")
    if laser_range is not None and laser_range not in ("A", "B", "C"):
        raise fail(f"--laser-range must be A, B or C, not {laser_range!r}")
    if log_kind not in ("auto", "corrected", "raw"):
        raise fail(f"--log-kind must be auto, corrected or raw, not {log_kind!r}")
    if log is None and log_kind != "auto":
        raise fail("--log-kind applies to a LOG, not to a --scenario")
    if seed < 0 or noise_seed < 0:
        raise fail("--seed and --noise-seed must be >= 0")
    if log is not None and not log.exists():
        raise fail(f"no such log file: {log}")
    bag = log is not None and is_rosbag(log)
    if log is not None and log.is_dir() and not bag:
        raise fail(f"{log} is a directory; give a CARMEN log file or a ROS bag "
                   f"({BAG_FORMS})")
    topics = {"--scan-topic": scan_topic, "--odom-topic": odom_topic,
              "--truth-topic": truth_topic}
    given = [flag for flag, value in topics.items() if value is not None]
    if given and not bag:
        raise fail(f"{', '.join(given)}: for a ROS bag, not for a "
                   f"{'CARMEN log' if log is not None else '--scenario'}")
    if bag and log_kind != "auto":
        raise fail("--log-kind applies to a CARMEN log, not to a ROS bag")
    for flag, value in topics.items():
        if value is not None and not value.strip():
            raise fail(f"{flag} must name a topic")
    if json_out is not None:
        _check_output(json_out, "--json")
    if map_png is not None:
        _check_output(map_png, "--map", image=True)
    if map_out is not None:
        if map_out.exists() and not map_out.is_dir():
            raise fail(f"--map-out {map_out} exists and is not a directory")
        for name in ("map.pgm", "map.yaml"):
            _check_output(map_out / name, "--map-out")
    recording: RosbagLog | None = None
    if bag:
        assert log is not None
        try:
            # Read before the run: a bad bag is one line and exit 2, not a traceback. A
            # long bag takes a while (about 12,000 scans/s): a spinner on a terminal.
            with Console(stderr=True).status(f"reading {log.name}"):
                recording = experiment.read_bag(log, scan_topic, odom_topic, truth_topic)
        except RosbagError as exc:
            raise fail(str(exc)) from None
        for note in recording.notes:
            typer.secho(f"note: {log}: {note}", fg=typer.colors.YELLOW, err=True)
    options: dict[str, Any] = {
        **experiment.filter_options(two_stage, motion_prior, fixed_beams, between_prior,
                                    line_refine, from_start),
        "degenerate_ratio": degenerate_ratio, "weak_search": weak_search,
        "climb_beam_spacing": climb_beam_spacing, "graze_margin": graze_margin}
    console = Console(stderr=True)
    failure = ""
    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), console=console,
                  transient=True, disable=not console.is_terminal) as bar:
        task = bar.add_task("SLAM", total=None)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        try:
            if recording is not None:
                assert log is not None
                result = experiment.run_rosbag(recording, log.name, particles, laser_range,
                                               seed, max_scans, progress, climb_free_test,
                                               options=options)
            elif log is not None:
                result = experiment.run_log(log, particles, laser_range, seed, noise_seed,
                                            max_scans, progress, climb_free_test,
                                            options=options,
                                            corrected={"auto": None, "corrected": True,
                                                       "raw": False}[log_kind])
            else:
                assert scenario is not None
                result = experiment.run_scenario(scenario, particles, laser_range or "C", seed,
                                                 max_scans, progress,
                                                 climb_free_test=climb_free_test,
                                                 options=options)
        except (CarmenFormatError, ValueError, OSError, EOFError) as exc:
            # Said after the progress display is gone, and naming the log.
            failure = str(exc)
            if log is not None and log.name not in failure:
                failure = f"{log}: {failure}"
    if failure:
        raise fail(failure)
    figures = result.figures
    for key in sorted(figures):
        typer.echo(f"{key:>24}: {figures[key]}")
    if json_out is not None:
        write_json(json_out, figures)
    if map_png is not None:
        try:
            experiment.render_map(result, map_png)
        except OSError as exc:
            raise fail(str(exc)) from None
    if map_out is not None:
        try:
            yml, _ = experiment.write_nav2_map(result, map_out)
        except OSError as exc:
            raise fail(f"--map-out {map_out}: {exc}") from None
        typer.echo(f"wrote {yml} and its image (nav2 map_server)", err=True)


def _bench_modes(modes_arg: str, particles: str, laser_ranges: str, seeds: int, world: str,
                 json_out: Path, two_stage: bool = True, motion_prior: bool = True,
                 fixed_beams: bool = True, between_prior: bool = True,
                 line_refine: bool = True, from_start: bool = True,
                 cluster: str = "local") -> None:
    """`jisa bench slam --mode autonomous,jisa`: sessions side by side per parameter set."""
    import statistics

    from rich.console import Console
    from rich.progress import MofNCompleteColumn, Progress
    from rich.table import Table

    from coordinator.cli.tables import print_table
    from coordinator.session.harness import SlamSessionCell, run_slam_session_cell
    from coordinator.session.slam_experiment import robot_config
    from coordinator.session.slam_scenarios import check_world
    from coordinator.session.sweep import SweepError, run_cells

    modes = [m.strip() for m in modes_arg.split(",") if m.strip()]
    if not modes or any(m not in ("autonomous", "jisa") for m in modes):
        raise fail("--mode takes autonomous and/or jisa, comma-separated")
    try:
        check_world(world)
    except ValueError as exc:
        raise fail(f"--scenario: {exc}") from None
    try:
        counts = [int(p) for p in particles.split(",") if p.strip()]
    except ValueError:
        raise fail("--particles takes comma-separated integers") from None
    if not counts or any(c < 1 for c in counts):
        raise fail("--particles takes positive integers")
    sets = [s.strip() for s in laser_ranges.split(",") if s.strip()]
    if not sets or any(s not in ("A", "B", "C") for s in sets):
        raise fail("--laser-ranges takes A, B and/or C")
    _check_output(json_out, "--json")
    robot = robot_config(two_stage, motion_prior, fixed_beams, between_prior, line_refine,
                         from_start)
    cells = [SlamSessionCell(world, m, laser, n, seed, robot)
             for laser in sets for n in counts for m in modes for seed in range(seeds)]
    console = Console(stderr=True)
    with Progress(*Progress.get_default_columns(), MofNCompleteColumn(), console=console,
                  transient=True, disable=not console.is_terminal) as progress:
        task = progress.add_task("sessions", total=len(cells))

        def advance(i: int, outcome: Any, done: int, total: int) -> None:
            progress.update(task, completed=done, description=f"{cells[i]} done")

        try:
            rows = run_cells(run_slam_session_cell, cells, cluster, advance)
        except SweepError as exc:
            raise sweep_failed(exc) from None
    table = Table(title=f"collaborative SLAM sessions on the {world}, {seeds} seeds per set")
    for col in ("set", "mode", "success", "robot map F1", "global map F1",
                "global map F1, area covered", "ATE m",
                "mapping time (sim s)", "requests", "wall s"):
        table.add_column(col, justify="left" if col in ("set", "mode") else "right")
    for laser in sets:
        for n in counts:
            for m in modes:
                rs = [r for r in rows if r["set"] == f"{laser}{n}" and r["mode"] == m]
                def mean(k: str, rs: list[dict[str, Any]] = rs) -> float:
                    vals = [float(r[k]) for r in rs if r.get(k) is not None]
                    return statistics.fmean(vals) if vals else float("nan")
                table.add_row(f"{laser}{n}", m, f"{sum(bool(r['success']) for r in rs)}/{len(rs)}",
                              f"{mean('robot_map_f1'):.3f}", f"{mean('global_map_f1'):.3f}",
                              f"{mean('global_map_f1_mapped'):.3f}",
                              f"{mean('ate_rmse_m'):.3f}", f"{mean('sim_seconds'):.0f}",
                              f"{statistics.fmean(sum(r['requests'].values()) for r in rs):.1f}",
                              f"{mean('wall_seconds'):.1f}")
    print_table(table)
    for m in modes:
        mine = [r for r in rows if r["mode"] == m]
        typer.echo(f"{m}: success {sum(bool(r['success']) for r in mine)}/{len(mine)}")
    json_out.parent.mkdir(parents=True, exist_ok=True)
    json_out.write_text(json.dumps(rows, indent=1, default=str))


def bench(
    particles: Annotated[str, typer.Option(help="comma-separated particle counts")] = "5,50,100",
    laser_ranges: Annotated[str, typer.Option(help="comma-separated sets")] = "A,B,C",
    seeds: Annotated[int, typer.Option(min=1, help="runs per set")] = 3,
    scenario: Annotated[str, typer.Option(help="simulated world")] = "loop",
    log: Annotated[Path | None, typer.Option(help=f"CARMEN log to add, run with 30 particles "
                                                  f"(default: {FREIBURG} in the SLAM data "
                                                  "directory, $JISA_SLAM_DATA, if present)")
                   ] = None,
    speed_particles: Annotated[str, typer.Option(
        help="particle counts for the speed rows (3 runs each, laser set C)")] = "30,100",
    json_out: Annotated[Path, typer.Option("-o", "--out", "--json",
                                           help="write all runs here (JSON)")] = Path(
        "runs/bench-slam.json"),
    mode: Annotated[str | None, typer.Option(
        help="Compare session modes instead, e.g. autonomous,jisa: whole collaborative "
        "SLAM sessions (robot, headset, supervisor, coordinator) in-process on the "
        "parameter sets; prints success rate, map F1 and mapping time side by side")] = None,
    two_stage: TwoStage = True,
    motion_prior: MotionPrior = True,
    fixed_beams: FixedBeams = True,
    between_prior: BetweenPrior = True,
    line_refine: LineRefine = True,
    from_start: FromStart = True,
    cluster: Cluster = "local",
) -> None:
    """The paper's grid (laser range A/B/C x particles x seeds on the loop) plus real logs.

    With --cluster ray the grid's runs (or the --mode sessions) are Ray tasks; the speed
    rows (timings want a quiet machine) and the log runs stay in this process."""
    check_cluster(cluster)
    if mode is not None:
        _bench_modes(mode, particles, laser_ranges, seeds, scenario, json_out, two_stage,
                     motion_prior, fixed_beams, between_prior, line_refine, from_start,
                     cluster)
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskID, TimeElapsedColumn
    from rich.table import Table

    from agents.sim.scenarios import scenario as make_scenario
    from agents.sim.scenarios import simulate
    from coordinator.cli.tables import print_table
    from coordinator.session import slam_experiment as experiment
    from coordinator.session.sweep import SweepError, run_cells

    try:
        counts = [int(p) for p in particles.split(",") if p.strip()]
        speed_counts = [int(p) for p in speed_particles.split(",") if p.strip()]
    except ValueError:
        raise fail("--particles and --speed-particles take comma-separated integers") from None
    sets = [s.strip() for s in laser_ranges.split(",") if s.strip()]
    if (not counts or any(c < 1 for c in counts) or any(c < 1 for c in speed_counts)
            or not sets or any(s not in ("A", "B", "C") for s in sets)):
        raise fail("particles must be positive integers and laser ranges among A, B, C")
    if log is not None and not log.is_file():
        raise fail(f"no such log file: {log}")
    _check_output(json_out, "--json")
    try:
        sc = make_scenario(scenario)
    except ValueError as exc:
        raise fail(str(exc)) from None
    console = Console()
    options = experiment.filter_options(two_stage, motion_prior, fixed_beams, between_prior,
                                          line_refine, from_start)
    # Each cell simulates its own run from its seed (0.5 s): a cell is a pure function of
    # its fields, wherever it runs.
    cells = [experiment.GridCell(scenario, rs, seed, n, options)
             for rs in sets for seed in range(seeds) for n in counts]

    def logged(i: int, figures: Any, done: int, total: int) -> None:
        if isinstance(figures, dict):
            console.log(f"[{done}/{total}] {cells[i]}: ATE {figures['ate_rmse_m']:.3f} m, "
                        f"success {figures['success']}, "
                        f"{figures['updates_per_s']:.1f} updates/s")
        else:  # a cell that failed on its worker
            console.log(f"[{done}/{total}] {figures}")

    try:
        runs = run_cells(experiment.run_grid_cell, cells, cluster, logged)
    except SweepError as exc:
        raise sweep_failed(exc) from None
    speed: dict[str, float] = {}
    sim_c = {seed: simulate(sc, "C", seed) for seed in range(3)}
    for n in speed_counts:
        ups = [experiment.run_scenario(scenario, n, "C", s, sim=sim_c[s],
                                       options=options).figures[
            "updates_per_s"] for s in range(3)]
        speed[str(n)] = statistics.median(ups)
        console.log(f"speed N={n}: updates/s {ups} median {speed[str(n)]}")
    logs: list[dict[str, Any]] = []
    log_path = log or experiment.default_data_dir() / FREIBURG
    if log_path.is_file():
        for noise_seed in range(seeds):
            with Progress("[progress.description]{task.description}", BarColumn(),
                          MofNCompleteColumn(), TimeElapsedColumn(), console=console,
                          transient=True, disable=not console.is_terminal) as bar:
                task = bar.add_task(f"{log_path.name} noise seed {noise_seed}", total=None)

                def progress(done: int, total: int, task: TaskID = task) -> None:
                    bar.update(task, completed=done, total=total)

                res = experiment.run_log(log_path, 30, None, 0, noise_seed, None, progress,
                                         options=options)
            logs.append(res.figures)
            console.log(f"{log_path.name} noise seed {noise_seed}: ATE "
                        f"{res.figures['ate_rmse_m']:.3f} m, RPE10 "
                        f"{res.figures['rpe10_trans_m']:.3f} m")
    elif log is None:
        console.log(f"shared log not found in {experiment.default_data_dir()}: skipped")

    table = Table(title=f"SLAM benchmark on '{scenario}' ({seeds} seeds per set)")
    for col in ("set", "particles", "success", "ATE m (mean)", "RPE10 m", "map F1",
                "updates/s"):
        table.add_column(col, justify="right")
    summary = []
    for rs in sets:
        for n in counts:
            rows = [r for r in runs if r["laser_range"] == rs and r["particles"] == n]
            ok = sum(bool(r["success"]) for r in rows)
            row = {
                "laser_range": rs, "particles": n, "runs": len(rows),
                "success_rate": ok / len(rows),
                "online_success_rate": sum(bool(r.get("online_success")) for r in rows) / len(rows),
                "ate_rmse_m": statistics.mean(r["ate_rmse_m"] for r in rows),
                "rpe10_trans_m": statistics.mean(r["rpe10_trans_m"] for r in rows),
                "map_f1": statistics.mean(r["map_f1"] for r in rows),
                "updates_per_s": statistics.median(r["updates_per_s"] for r in rows),
            }
            summary.append(row)
            table.add_row(rs, str(n), f"{ok}/{len(rows)}", f"{row['ate_rmse_m']:.3f}",
                          f"{row['rpe10_trans_m']:.3f}", f"{row['map_f1']:.3f}",
                          f"{row['updates_per_s']:.1f}")
    total_ok = sum(bool(r["success"]) for r in runs)
    online_ok = sum(bool(r.get("online_success")) for r in runs)
    print_table(table, console)
    console.print(f"overall success rate: {total_ok}/{len(runs)} = "
                  f"{100 * total_ok / max(len(runs), 1):.1f}% (paper, GMapping autonomous: 57.4%); "
                  f"judged on the poses as published online: {online_ok}/{len(runs)}")
    console.print(f"median updates/s on set C: {speed}")
    for r in logs:
        console.print(f"{r['source']} noise seed {r['noise_seed']}: ATE {r['ate_rmse_m']:.3f} m "
                      f"(odometry {r['odom_ate_rmse_m']:.3f} m), RPE10 {r['rpe10_trans_m']:.3f} m "
                      f"/ {r['rpe10_rot_deg']:.2f} deg, {r['updates_per_s']:.1f} updates/s")
    write_json(json_out, {"scenario": scenario, "summary": summary, "runs": runs,
                           "success_rate": total_ok / max(len(runs), 1),
                           "online_success_rate": online_ok / max(len(runs), 1),
                           "updates_per_s_median": speed, "logs": logs})
    console.print(f"wrote {json_out}")
