"""The log world: a recorded laser log played as the world of a SLAM session.

Theory of operation. A recording cannot be driven: the robot went where it went, and
a pose request cannot stop it. So this world only plays. The launcher reads the log
(a CARMEN log or a ROS bag, `coordinator.session.slam_log_scenarios`) and
publishes it right after `session.start` as `slam.log` chunks (`log_chunks`), which
are recorded like every other event: the log's content reaches this reducer as its
inputs, never as a file it opens (DESIGN rules 1 and 7). Once every chunk is in, the
world sets a timer at the log time of its first scan; each `timer.fired` publishes
the scans due by then as `slam.scan` (ranges and the odometry pose at that scan) and,
when the log has a reference trajectory (a corrected CARMEN log's poses, a bag's
truth topic), `slam.truth` (the headset pose is the robot's: there is no headset),
then sets the timer of the next scan. Time is the log's own, from 0.1 s after the
session starts (`LEAD_NS`): with a simulated supervisor (rate 0, nobody needing every
tick) the clock jumps from scan to scan, and with a person (rate 1) the log plays at
its recorded pace. After the last scan: `slam.finished` ("end of the log").

The world never reads `slam.cmd`: the robot's "awaiting pose" halts nothing here. How
the robot lives with that is its own business (`world_halts: false` in
`agents.robot.agent`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.sim.carmen import CarmenLog
from bus_schema import Envelope, Event, key_expr
from bus_schema.events import TimerFired, TimerSet, rejection
from bus_schema.slam import SlamFinished, SlamLog, SlamScan, SlamTruth, pose_of

FloatArray = NDArray[np.float64]

#: Session time of the log's first scan: one tick after the start, so that its timer
#: is due after the chunks have arrived.
LEAD_NS = 100_000_000
#: Readings per `slam.log` chunk (about 1 MiB of ranges): well under the bus's message
#: limit, and few chunks for a log of a few hundred scans.
CHUNK_READINGS = 1 << 17
#: The filter's longest usable beam by default (GMapping's maxRange, `SlamConfig`):
#: a no-return reading is written just past it (see `log_chunks`).
FILTER_MAX_RANGE_M = 80.0
TIMER = "log-scan:"


def uniform_angles(log: CarmenLog) -> tuple[float, float]:
    """(angle_min, angle_step) shared by every scan of `log`; ValueError when its scans
    do not share one evenly spaced set of beams (a `slam.scan` carries only those two)."""
    first = log.scans[0].angles
    if len(first) < 2:
        raise ValueError("the log's scans need at least two beams")
    step = float(first[1] - first[0])
    even = first[0] + np.arange(len(first)) * step
    for s in log.scans:
        if len(s.angles) != len(first) or not np.allclose(s.angles, even, atol=1e-9):
            raise ValueError("the log's scans do not share one evenly spaced set of beam "
                             "angles, which a session's scans need")
    return float(first[0]), step


def no_return_range(ranges: NDArray[np.float64]) -> float:
    """The reading that stands for "no return" where a reading must be finite (a scan
    on the bus, a LaserScan's `range_max`): past both the longest reading of `ranges`
    and the filter's longest usable beam, so the filter leaves those beams out exactly
    as it leaves out inf and nan."""
    finite = np.isfinite(ranges)
    top = float(ranges[finite].max()) if finite.any() else 0.0
    return float(math.floor(max(top, FILTER_MAX_RANGE_M)) + 1.0)


def log_chunks(log: CarmenLog, source: str, max_scans: int | None = None,
               lead_ns: int = LEAD_NS) -> list[SlamLog]:
    """The `slam.log` events of `log` (its first `max_scans` scans). Stamps become
    session times (`lead_ns` + the log time since the first scan). Ranges must be
    finite on the bus: a no-return or invalid reading (inf, nan) becomes `max_range`,
    set past both the longest reading and the filter's longest usable beam, so the
    filter leaves those beams out exactly as it leaves out inf and nan in `jisa slam
    run`."""
    scans = log.scans[:max_scans] if max_scans else log.scans
    if not scans:
        raise ValueError("the log has no scans to play")
    angle_min, angle_step = uniform_angles(log)
    ranges = np.array([s.ranges for s in scans], dtype=np.float64)
    miss = no_return_range(ranges)
    ranges = np.where(np.isfinite(ranges), ranges, miss)
    t0 = scans[0].stamp_ns
    stamps = np.array([lead_ns + s.stamp_ns - t0 for s in scans], dtype=np.int64)
    odom = np.array([s.odom for s in scans], dtype=np.float64)
    truth = (np.asarray(log.ground_truth[: len(scans)], dtype=np.float64)
             if log.ground_truth is not None else np.zeros((0, 3)))
    per = max(1, CHUNK_READINGS // ranges.shape[1])
    out = []
    for a in range(0, len(scans), per):
        b = min(a + per, len(scans))
        out.append(SlamLog(source, a, len(scans), stamps[a:b].copy(),
                           np.ascontiguousarray(ranges[a:b]), angle_min, angle_step, miss,
                           np.ascontiguousarray(odom[a:b]),
                           np.ascontiguousarray(truth[a:b]) if len(truth) else
                           np.zeros((0, 3))))
    return out


@dataclass
class LogWorldState:
    player: str
    source: str = ""
    total: int = -1
    angle_min: float = 0.0
    angle_step: float = 0.0
    max_range: float = 0.0
    has_truth: bool = False
    stamps: list[int] = field(default_factory=list)
    ranges: list[FloatArray] = field(default_factory=list)
    odom: list[FloatArray] = field(default_factory=list)
    truth: list[FloatArray] = field(default_factory=list)
    next: int = 0
    """The next scan to publish."""
    finished: bool = False

    @property
    def received(self) -> int:
        return len(self.stamps)


class LogWorldAgent:
    kind = "log-world"
    wants_clock = False

    def init(self, agent_id: str, config: Mapping[str, Any], seed: int) -> LogWorldState:
        # Nothing random: the log is what happened; a corrected log's odometry noise
        # was drawn by the launcher from the session seed, and is in the chunks.
        return LogWorldState(player=str(config.get("player", "launcher")))

    def subscriptions(
        self, session: str, agent_id: str, config: Mapping[str, Any]
    ) -> Sequence[str]:
        return (key_expr(session, str(config.get("player", "launcher")), SlamLog.STREAM),)

    def digest(self, state: LogWorldState) -> str:
        h = hashlib.sha256(f"{state.source}:{state.total}:{state.received}:{state.next}:"
                           f"{state.finished}".encode())
        return h.hexdigest()[:16]

    def step(self, state: LogWorldState, env: Envelope
             ) -> tuple[LogWorldState, Sequence[Event]]:
        b = env.body
        if isinstance(b, SlamLog) and env.source == state.player:
            why = self._chunk_error(state, b)
            if why is not None:
                return state, [rejection(env, f"log chunk at scan {b.first}: {why}",
                                         error_type="LogRejected")]
            return state, self._take(state, env, b)
        if isinstance(b, TimerFired) and b.timer_id == f"{TIMER}{state.next}" \
                and state.received == state.total and not state.finished:
            return state, self._play(state, env.stamp_ns)
        return state, ()

    @staticmethod
    def _chunk_error(state: LogWorldState, b: SlamLog) -> str | None:
        """Why chunk `b` cannot follow what has arrived, or None (checked before any
        change: a rejected chunk leaves the state as it was)."""
        k = len(b.stamps_ns)
        if state.total >= 0 and state.received >= state.total:
            return "the whole log has arrived already"
        if b.first != state.received:
            return f"expected the chunk at scan {state.received}"
        if state.total >= 0 and (b.total != state.total or b.source != state.source):
            return "not the log of the chunks before"
        if k == 0 or b.total < b.first + k:
            return f"{k} scans from {b.first} do not fit a log of {b.total}"
        if b.ranges.ndim != 2 or b.ranges.shape[0] != k or b.ranges.shape[1] < 1:
            return f"ranges of shape {b.ranges.shape} are not ({k}, beams)"
        if b.odom.shape != (k, 3) or b.truth.shape not in ((k, 3), (0, 3)):
            return f"odometry {b.odom.shape} and truth {b.truth.shape} are not ({k}, 3)"
        if not (b.max_range > 0 and abs(b.angle_min) <= 4 * math.pi
                and 0 < abs(b.angle_step) <= 2 * math.pi):
            return "beam angles or the no-return reading are not those of a laser scan"
        if state.received and (len(b.truth) > 0) != state.has_truth:
            return "some chunks have a reference trajectory and some do not"
        if state.received and (b.ranges.shape[1] != len(state.ranges[0])
                               or (b.angle_min, b.angle_step, b.max_range)
                               != (state.angle_min, state.angle_step, state.max_range)):
            return "its beams are not those of the chunks before"
        last = state.stamps[-1] if state.stamps else 0
        if b.stamps_ns[0] < max(last, 1) or np.any(np.diff(b.stamps_ns) < 0):
            return "its times go backwards (or start at 0)"
        return None

    @staticmethod
    def _take(state: LogWorldState, env: Envelope, b: SlamLog) -> list[Event]:
        if state.total < 0:
            state.source, state.total = b.source, int(b.total)
            state.angle_min, state.angle_step = float(b.angle_min), float(b.angle_step)
            state.max_range, state.has_truth = float(b.max_range), len(b.truth) > 0
        state.stamps += [int(t) for t in b.stamps_ns]
        state.ranges += [np.array(r, dtype=np.float64) for r in b.ranges]
        state.odom += [np.array(o, dtype=np.float64) for o in b.odom]
        state.truth += [np.array(t, dtype=np.float64) for t in b.truth]
        if state.received < state.total:
            return []
        return [TimerSet(f"{TIMER}0", max(state.stamps[0], env.stamp_ns + 1), "log scan")]

    @staticmethod
    def _play(state: LogWorldState, now_ns: int) -> list[Event]:
        """Every scan due by `now_ns`, then the next scan's timer or the end."""
        out: list[Event] = []
        while state.next < state.total and (not out or state.stamps[state.next] <= now_ns):
            k = state.next
            out.append(SlamScan(k, state.ranges[k], state.angle_min, state.angle_step,
                                state.max_range, pose_of(state.odom[k])))
            if state.has_truth:
                truth = pose_of(state.truth[k])
                out.append(SlamTruth(k, truth, truth))
            state.next += 1
        if state.next < state.total:
            out.append(TimerSet(f"{TIMER}{state.next}",
                                max(state.stamps[state.next], now_ns + 1), "log scan"))
        else:
            state.finished = True
            out.append(SlamFinished(detail=f"end of the log {state.source}: "
                                           f"{state.total} scans"))
        return out
