"""One SLAM run, start to finish: events in, filter, figures out.

This is the harness the CLI and the benchmark share. The filter stays a pure
reducer; reading the log and timing the run happen here.
"""

from __future__ import annotations

import json
import math
import os
import resource
import time
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from agents.grid.geometry import GridGeometry
from agents.grid.render import occupancy_image
from agents.robot import metrics
from agents.robot.config import AGENT_OWN_FIELDS, LASER_RANGE_SETS, SlamConfig
from agents.robot.events import LaserScan, Odometry, PoseEstimate
from agents.robot.rbpf import RBPF

if TYPE_CHECKING:
    from agents.sim.carmen import CarmenLog, OdometryNoise
    from agents.sim.rosbag import RosbagLog

FloatArray = NDArray[np.float64]
Progress = Callable[[int, int], None]

SLAM_DATA_ENV = "JISA_SLAM_DATA"


def default_data_dir() -> Path:
    """``../shared/data/slam`` next to the checkout, or ``$JISA_SLAM_DATA``."""
    override = os.environ.get(SLAM_DATA_ENV)
    if override:
        return Path(override)
    repo_root = Path(__file__).resolve().parents[2]
    return repo_root.parent / "shared" / "data" / "slam"


@dataclass
class RunResult:
    figures: dict[str, Any]
    occupancy: NDArray[np.int8]
    geometry: GridGeometry
    estimate: FloatArray
    truth: NDArray[np.bool_] | None = None
    truth_geometry: GridGeometry | None = None
    #: The run's result trajectory (the best particle's own path) and the ground truth
    #: at its scans, where the log or the simulation has one.
    trajectory: FloatArray | None = None
    reference: FloatArray | None = None


def config_for(particles: int, laser_range: str | None, climb_free_test: bool = True,
               options: Mapping[str, Any] | None = None) -> SlamConfig:
    """The configuration of a run; ``options`` are further SlamConfig fields (and win
    over ``climb_free_test``: ``--set climb_free_test=false`` is the flag's twin)."""
    cfg = SlamConfig(**{"particles": particles, "climb_free_test": climb_free_test,
                        **(options or {})})
    if laser_range is not None:
        if laser_range not in LASER_RANGE_SETS:
            raise ValueError(f"unknown laser range set {laser_range!r}; choose one of "
                             f"{', '.join(LASER_RANGE_SETS)}")
        urange, max_range = LASER_RANGE_SETS[laser_range]
        cfg = cfg.replace(max_urange=urange, max_range=max_range)
    return cfg


def key_values(items: Sequence[str], flag: str, known: Collection[str] | None = None,
               what: str = "") -> list[tuple[str, Any]]:
    """The (KEY, VALUE) pairs of a repeatable ``FLAG KEY=VALUE`` (VALUE is JSON:
    ``true``, ``0.0025``, ``'"map"'``), in order; ValueError, one line, for an item that
    is not KEY=VALUE, a KEY outside ``known`` (None: any; ``what`` says what they are),
    a VALUE that is not JSON."""
    pairs: list[tuple[str, Any]] = []
    for item in items:
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ValueError(f"{flag} takes KEY=VALUE, not {item!r}")
        if known is not None and key not in known:
            raise ValueError(f"{flag} {key}: not {what}; settable: {', '.join(sorted(known))}")
        try:
            pairs.append((key, json.loads(value)))
        except json.JSONDecodeError:
            raise ValueError(f"{flag} {key}: {value!r} is not a JSON value (a string needs "
                             "its quotes)") from None
    return pairs


def set_options(items: Sequence[str]) -> dict[str, Any]:
    """SlamConfig fields from the benchmarks' repeatable ``--set FIELD=VALUE``."""
    return dict(key_values(items, "--set", {f.name for f in fields(SlamConfig)},
                           "a SlamConfig field"))


def robot_options(items: Sequence[str], flag: str = "--robot") -> dict[str, Any]:
    """The robot's user keys (``agents.robot.agent.USER_KEYS``) from a repeatable ``FLAG
    KEY=VALUE``, each value checked for its kind and range; ``filter`` entries add up
    over repeats. ValueError, one line, names what is wrong."""
    from agents.robot.agent import USER_KEYS, check_user_value

    options: dict[str, Any] = {}
    for key, value in key_values(items, flag, USER_KEYS, "a key a session may set"):
        try:
            check_user_value(key, value)
        except ValueError as exc:
            raise ValueError(f"{flag} {exc}") from None
        options[key] = {**options.get("filter", {}), **value} if key == "filter" else value
    return options


def supervisor_options(items: Sequence[str], flag: str) -> dict[str, Any]:
    """The simulated SLAM supervisor's behaviour keys
    (``agents.supervisor.slam_sim.BEHAVIOUR_KEYS``) from a repeatable ``FLAG KEY=VALUE``,
    its ``judge`` checked. ValueError, one line, names what is wrong."""
    from agents.supervisor.slam_sim import BEHAVIOUR_KEYS, check_behaviour

    return check_behaviour(dict(key_values(items, flag, BEHAVIOUR_KEYS,
                                           "a key of the simulated supervisor's behaviour")))


def with_robot_options(config: Mapping[str, Any] | None, options: Mapping[str, Any]
                       ) -> dict[str, Any]:
    """A robot config with ``options`` over it, the ``filter`` entries merged."""
    base = dict(config or {})
    out = {**base, **options}
    if "filter" in options:
        out["filter"] = {**base.get("filter", {}), **options["filter"]}
    return out


def benchmark_robot(base: Mapping[str, Any] | None, options: Mapping[str, Any],
                    robot_items: Sequence[str]) -> dict[str, Any] | None:
    """A benchmark's robot config: ``base`` (None: the agent's defaults) with its
    SlamConfig fields ``options`` (``set_options`` of its ``--set``) over the filter,
    then its ``--robot KEY=VALUE`` keys over that. ValueError, one line, names what is
    wrong."""
    extra = robot_options(robot_items)
    robot = with_robot_options(base, {"filter": options}) if options else base
    return with_robot_options(robot, extra) if extra else (
        None if robot is None else dict(robot))


def filter_options(two_stage: bool = True, motion_prior: bool = True,
                   fixed_beams: bool = True, between_prior: bool = True,
                   line_refine: bool = True, from_start: bool = True) -> dict[str, bool]:
    """The SlamConfig fields the filter flags (`--single-stage`, `--no-motion-prior`,
    `--no-fixed-beams`, `--no-between-prior`, `--no-line-refine`, `--no-from-start`) of
    `jisa slam run`, `jisa bench slam` and the benchmarks set."""
    return {"unbiased_refine": two_stage, "climb_from_odometry": motion_prior,
            "fuse_motion_prior": motion_prior, "refine_fixed_beams": fixed_beams,
            "prior_from_between": between_prior, "line_refine": line_refine,
            "refine_from_start": from_start}


def robot_config(two_stage: bool = True, motion_prior: bool = True,
                 fixed_beams: bool = True, between_prior: bool = True,
                 line_refine: bool = True, from_start: bool = True) -> dict[str, Any] | None:
    """The robot agent's config for a session with these filter flags: None (the
    agent's defaults, and so the same recorded config as a plain session) when they
    are the defaults, else the filter's SlamConfig fields under ``filter``."""
    options = filter_options(two_stage, motion_prior, fixed_beams, between_prior, line_refine,
                             from_start)
    return None if options == filter_options() else {"filter": options}


def effective_filter(robot: Mapping[str, Any] | None) -> dict[str, Any]:
    """The filter a session's robot runs with: its config's ``filter`` over SlamConfig's
    defaults, without the fields the session sets itself. A benchmark's result rows
    carry it, so that a result file names its filter even when nothing was overridden."""
    cfg = SlamConfig(**dict((robot or {}).get("filter") or {}))
    return {k: v for k, v in cfg.to_dict().items() if k not in AGENT_OWN_FIELDS}


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_events(events: Sequence[LaserScan | Odometry], n_scans: int, cfg: SlamConfig, seed: int,
               initial_pose: FloatArray, progress: Progress | None = None) -> tuple[
                   RBPF, FloatArray, float]:
    slam = RBPF(cfg, seed=seed, initial_pose=(float(initial_pose[0]), float(initial_pose[1]),
                                              float(initial_pose[2])))
    poses: list[FloatArray] = []
    start = time.perf_counter()
    for event in events:
        for out in slam.step(event):
            if isinstance(out, PoseEstimate):
                poses.append(out.pose)
        if progress is not None and isinstance(event, LaserScan):
            progress(slam.scans, n_scans)
    seconds = time.perf_counter() - start
    return slam, np.array(poses), seconds


def _figures(slam: RBPF, est: FloatArray, seconds: float, gt: FloatArray | None,
             odom: FloatArray) -> dict[str, Any]:
    f: dict[str, Any] = {
        "scans": slam.scans,
        "updates": slam.updates,
        "seconds": round(seconds, 3),
        "scans_per_s": round(slam.scans / seconds, 2) if seconds > 0 else math.inf,
        "updates_per_s": round(slam.updates / seconds, 2) if seconds > 0 else math.inf,
        "particles": slam.config.particles,
        # Which filter ran (the defaults changed between rounds: say it in the figures).
        "climb_free_test": slam.config.climb_free_test,
        "unbiased_refine": slam.config.unbiased_refine,
        "refine_from_start": slam.config.refine_from_start,
        "refine_scale": slam.config.refine_scale,
        "climb_from_odometry": slam.config.climb_from_odometry,
        "fuse_motion_prior": slam.config.fuse_motion_prior,
        "refine_fixed_beams": slam.config.refine_fixed_beams,
        "prior_from_between": slam.config.prior_from_between,
        "line_refine": slam.config.line_refine,
        "degenerate_ratio": slam.config.degenerate_ratio,
        "weak_search": slam.config.weak_search,
        "climb_beam_spacing": slam.config.climb_beam_spacing,
        "graze_margin": slam.config.graze_margin,
        "resamples": slam.memory.resamples,
        "between_matched": slam.memory.between_matched,
        "final_n_eff": round(slam.n_eff, 3),
        "peak_rss_mib": round(_peak_rss_mib(), 1),
        # The maps' memory at the end: tile pools (shared copy-on-write tiles) + tables.
        "map_mib": round(slam.maps.nbytes / 2**20, 1),
        "map_tiles": slam.maps.tiles_in_use,
        "map_tiles_copied": slam.maps.tiles_copied,
        "digest": slam.digest(),
    }
    if gt is not None and len(gt) == len(est):
        # The SLAM result is the best particle's own trajectory (the path its map was
        # built from, as in GMapping's trajectory tree); ``online_*`` are the poses as
        # published scan by scan, before later evidence picked a different particle.
        online = est
        est = slam.trajectory()
        r = metrics.rpe(est, gt, 10)
        ro = metrics.rpe(odom, gt, 10)
        r_online = metrics.rpe(online, gt, 10)
        check = metrics.overlay_check(est, gt)
        scale, sim2_rmse = metrics.trajectory_scale(est, gt)
        f.update({
            "online_ate_rmse_m": round(metrics.ate_rmse(online, gt), 4),
            "online_rpe10_trans_m": round(r_online.trans_mean_m, 4),
            "online_rpe10_rot_deg": round(r_online.rot_mean_deg, 4),
            "online_success": metrics.success(online, gt),
            "ate_rmse_m": round(metrics.ate_rmse(est, gt), 4),
            "sim2_scale": round(scale, 5),
            "sim2_ate_rmse_m": round(sim2_rmse, 4),
            "rpe10_trans_m": round(r.trans_mean_m, 4),
            "rpe10_trans_std_m": round(r.trans_std_m, 4),
            "rpe10_rot_deg": round(r.rot_mean_deg, 4),
            "rpe10_rot_std_deg": round(r.rot_std_deg, 4),
            "odom_ate_rmse_m": round(metrics.ate_rmse(odom, gt), 4),
            "odom_rpe10_trans_m": round(ro.trans_mean_m, 4),
            "odom_rpe10_rot_deg": round(ro.rot_mean_deg, 4),
            "revisits": check.revisits,
            "revisit_worst_trans_m": round(check.worst_trans_m, 4),
            "revisit_worst_rot_deg": round(check.worst_rot_deg, 4),
            "success": metrics.success(est, gt),
        })
    return f


def run_log(path: Path, particles: int = 30, laser_range: str | None = None, seed: int = 0,
            noise_seed: int = 0, max_scans: int | None = None,
            progress: Progress | None = None, climb_free_test: bool = True,
            options: Mapping[str, Any] | None = None, corrected: bool | None = None,
            noise: OdometryNoise | None = None) -> RunResult:
    """The filter over a CARMEN log; `corrected` None tells a corrected log by its
    fields (`agents.sim.carmen`), True / False says which it is; `noise` the model of
    a corrected log's synthesised odometry (None: the issue's default)."""
    from agents.sim.carmen import read_carmen

    log = read_carmen(path, noise_seed=noise_seed, corrected=corrected, noise=noise)
    return run_carmen(log, path.name, particles, laser_range, seed, noise_seed, max_scans,
                      progress, climb_free_test, options)


def run_carmen(log: CarmenLog, source: str, particles: int = 30,
               laser_range: str | None = None, seed: int = 0, noise_seed: int = 0,
               max_scans: int | None = None, progress: Progress | None = None,
               climb_free_test: bool = True, options: Mapping[str, Any] | None = None
               ) -> RunResult:
    """The filter over a parsed log (`agents.sim.carmen.build_log`) named `source`."""
    scans = log.scans[:max_scans] if max_scans else log.scans
    last = scans[-1].stamp_ns
    kept = {id(s) for s in scans}
    events = [e for e in log.events() if e.stamp_ns <= last
              and (not isinstance(e, LaserScan) or id(e) in kept)]
    cfg = config_for(particles, laser_range, climb_free_test, options)
    odom = np.array([s.odom for s in scans])
    slam, est, seconds = run_events(events, len(scans), cfg, seed, odom[0], progress)
    gt = log.ground_truth[: len(scans)] if log.ground_truth is not None else None
    fig = {"source": source, "beams": log.beams, "noise_seed": noise_seed, "seed": seed,
           "laser_range": laser_range, "corrected": log.corrected}
    fig.update(_figures(slam, est, seconds, gt, odom))
    return RunResult(fig, slam.best_occupancy(), slam.maps.geometry, est,
                     trajectory=slam.trajectory(), reference=gt)


def read_bag(path: Path, scan_topic: str | None = None, odom_topic: str | None = None,
             truth_topic: str | None = None) -> RosbagLog:
    """A rosbag2 recording's events (`agents.sim.rosbag`; RosbagError names its fault);
    topics None are the defaults (/scan, /odom or else /tf, no ground truth)."""
    from agents.sim import rosbag

    return rosbag.read_rosbag(path, scan_topic=scan_topic or rosbag.DEFAULT_SCAN_TOPIC,
                              odom_topic=odom_topic, truth_topic=truth_topic)


def run_rosbag(bag: RosbagLog, source: str, particles: int = 30,
               laser_range: str | None = None, seed: int = 0, max_scans: int | None = None,
               progress: Progress | None = None, climb_free_test: bool = True,
               options: Mapping[str, Any] | None = None) -> RunResult:
    """The filter over a read rosbag2 recording (`read_bag`) named `source`: the CARMEN
    run on the same events, with the bag's topics and laser offset in the figures."""
    result = run_carmen(bag.log, source, particles, laser_range, seed, 0, max_scans, progress,
                        climb_free_test, options)
    fig = result.figures
    # A bag's odometry is recorded, not synthesised: no noise seed, no CARMEN log kind.
    fig.pop("noise_seed", None)
    fig.pop("corrected", None)
    fig.update({**bag.reading(),
                "laser_offset": [round(float(v), 6) for v in bag.laser_offset]})
    return result


def write_nav2_map(result: RunResult, directory: Path) -> tuple[Path, Path]:
    """The run's map (the best particle's) as nav2 map_server's map.yaml + map.pgm."""
    from agents.grid.nav2 import write_map

    return write_map(directory, result.occupancy, result.geometry)


def run_scenario(name: str, particles: int = 30, laser_range: str = "C", seed: int = 0,
                 max_scans: int | None = None, progress: Progress | None = None,
                 sim: Any | None = None, climb_free_test: bool = True,
                 options: Mapping[str, Any] | None = None) -> RunResult:
    from agents.sim.scenarios import scenario, simulate

    sc = scenario(name)
    run = sim if sim is not None else simulate(sc, laser_range, seed, max_scans=max_scans)
    cfg = config_for(particles, laser_range, climb_free_test, options)
    odom = run.odometry_at_scans
    slam, est, seconds = run_events(run.scans, len(run.scans), cfg, seed, run.ground_truth[0],
                                    progress)
    fig: dict[str, Any] = {"source": f"scenario:{name}", "beams": run.lidar.beams,
                           "seed": seed, "laser_range": laser_range}
    fig.update(_figures(slam, est, seconds, run.ground_truth, odom))
    truth, tg = sc.world.truth_grid(slam.config.delta)
    occ = slam.best_occupancy()
    scores = metrics.map_scores(occ, slam.maps.geometry, truth, tg)
    # What a LiDAR at its height could have seen at all: the floor to judge it by.
    visible, vg = sc.world.truth_grid(slam.config.delta, z=run.lidar.mount_height,
                                      see_glass=False)
    visible_scores = metrics.map_scores(occ, slam.maps.geometry, visible, vg)
    fig.update({
        "map_precision": round(scores.precision, 4),
        "map_recall": round(scores.recall, 4),
        "map_f1": round(scores.f1, 4),
        "map_f1_mapped": round(scores.f1_mapped, 4),
        "map_f1_lidar_visible": round(visible_scores.f1, 4),
    })
    return RunResult(fig, occ, slam.maps.geometry, est, truth, tg,
                     trajectory=slam.trajectory(), reference=run.ground_truth)


def render_map(result: RunResult, path: Path) -> None:
    """PNG of the map: free white, occupied black, unknown grey, true walls red."""
    import cv2

    occ, g = result.occupancy, result.geometry
    img = np.repeat(occupancy_image(occ)[:, :, None], 3, axis=2)
    if result.truth is not None and result.truth_geometry is not None:
        tg = result.truth_geometry
        rr, cc = np.nonzero(result.truth)
        mc = np.floor((tg.x0 + (cc + 0.5) * tg.delta - g.x0) / g.delta).astype(np.int64)
        mr = np.floor((tg.y0 + (rr + 0.5) * tg.delta - g.y0) / g.delta).astype(np.int64)
        ok = (mc >= 0) & (mc < g.cols) & (mr >= 0) & (mr < g.rows)
        img[mr[ok], mc[ok]] = (0, 0, 255)
    if not cv2.imwrite(str(path), img[::-1]):
        raise OSError(f"could not write {path}")


@dataclass(frozen=True)
class GridCell:
    """One run of the paper's grid (`jisa bench slam`): a laser range set, a particle
    count and a seed on a simulated world; `options` further SlamConfig fields."""

    scenario: str
    laser_range: str
    seed: int
    particles: int
    options: Mapping[str, Any] | None = None
    max_scans: int | None = None

    def __str__(self) -> str:
        return f"{self.scenario} set {self.laser_range} N={self.particles} seed {self.seed}"


def run_grid_cell(cell: GridCell) -> dict[str, Any]:
    """A grid cell's figures: its world simulated from its seed and the filter over it
    (the sweep's cell function: a pure function of the cell but for the timings)."""
    return run_scenario(cell.scenario, cell.particles, cell.laser_range, cell.seed,
                        cell.max_scans, options=cell.options).figures
