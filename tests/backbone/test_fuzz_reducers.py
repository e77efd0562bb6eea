"""Every reducer of the catalogue fed well-typed but hostile events (rule 6 of the
design: bad input is data, not a crash): a step never raises, its outputs round-trip
through the codec, and a rejection leaves the state as it was. The budget here is
small; `benchmarks/fuzz_reducers.py` runs the same properties on 10^5 inputs and more.
The regression tests at the end are inputs the fuzzer once broke a reducer with."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bus_schema import Envelope
from bus_schema.events import (
    Error,
    HelpRequest,
    HelpResponse,
    Intervention,
)
from bus_schema.interventions import DrawLine, FreeRegion
from bus_schema.slam import SlamMapDelta, SlamScan

from . import fuzz

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy on hostile values
EXAMPLES = 250
"""Examples per reducer (each up to 4 events): the whole file in well under a minute."""

FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=list(HealthCheck))


def _assert_clean(tally: fuzz.Tally) -> None:
    if tally.problems:
        p = tally.problems[0]
        raise AssertionError(f"{p.kind}: {p.what} on {p.event.kind} from "
                             f"{p.event.source} {p.event.body!r:.600}\n{p.detail}")


@pytest.mark.parametrize("kind", sorted(fuzz.REDUCERS))
def test_hostile_events_never_break_a_reducer(kind: str) -> None:
    @FUZZ
    @given(data=st.data())
    def run(data: st.DataObject) -> None:
        _assert_clean(fuzz.check(kind, data.draw(fuzz.inputs_for(kind))))

    run()


def test_every_kind_and_reducer_is_covered() -> None:
    from agents.runtime.catalog import AGENT_KINDS
    from bus_schema import REGISTRY

    assert set(fuzz.REDUCERS) == set(AGENT_KINDS)
    assert set(c.KIND for c in fuzz.ALL_KINDS) == set(REGISTRY.kinds)


def test_a_rejection_is_told_apart_and_the_fingerprint_sees_a_change() -> None:
    env = Envelope("s", "a", 3, 0, HelpResponse("x", "approve", "a"))
    err = Error("reducer", "Rejected", "no", rejected_key=env.key, rejected_id=env.id)
    assert fuzz.is_rejection(env, [err]) and not fuzz.is_rejection(env, [])
    assert not fuzz.is_rejection(env, [err, HelpResponse("x", "approve", "a")])
    case = fuzz.fresh("coordinator")
    before = fuzz.fingerprint(case.state)
    case.state.counts["x"] += 1
    assert fuzz.fingerprint(case.state) != before


# ---------------------------------------------------------------- regressions


def _one(kind: str, source: str, body: object, stamp_ns: int | None = None) -> fuzz.Tally:
    base = fuzz.base_case(kind)
    env = Envelope("s", source, 0, base.ctx.now_ns + 1 if stamp_ns is None else stamp_ns,
                   body)  # type: ignore[arg-type]
    return fuzz.check(kind, [env])


def test_a_slam_supervisor_rejects_a_global_delta_it_cannot_fold() -> None:
    delta = SlamMapDelta("global", 3, False, 0.0, 0.0, 0.05, 2, 2, np.zeros(0, np.int64),
                         np.zeros(0, np.int8))  # not its grid's shape: no keyframe for it
    tally = _one("slam-supervisor", "coordinator", delta)
    _assert_clean(tally)
    assert tally.rejections == 1
    _assert_clean(_one("slam-supervisor", "supervisor", delta))  # not the coordinator's


def test_the_world_rejects_a_route_that_is_not_waypoints() -> None:
    from bus_schema.slam import SlamWalk

    tally = _one("world", "supervisor", SlamWalk(np.array([[0.6]]), speed=0.0))
    _assert_clean(tally)
    assert tally.rejections == 1


def test_the_console_shows_a_pose_whose_covariance_is_not_a_matrix_of_3() -> None:
    from bus_schema.slam import SlamPose

    pose = SlamPose(1, (1.0, 1.0, 0.0), (1.0, 1.0, 0.0), np.zeros((7, 1)), 2.0, True)
    _assert_clean(_one("console", "robot", pose))


@pytest.mark.parametrize("scan", [
    SlamScan(1, np.zeros(0), 0.0, 0.01, 8.0, (1.0, 1.0, 0.0)),  # no beam
    SlamScan(1, np.zeros(2), -1.7976931348623157e308, 1e-300, 4.0, (1.0, 1.0, 0.0)),
    SlamScan(1, np.zeros(2), 0.0, 0.01, 4.0, (4.5e16, 0.0, 0.0)),  # grids without bound
    SlamScan(1, np.array([20.0, 3.1, 0.5, -1.7976931348623157e308, 1.0]), 0.0, 1.0, 1.0,
             (1.7976931348623157e308, -6.1e16, 1e9)),
], ids=["no-beam", "angles", "far-odometry", "overflow"])
def test_the_robot_rejects_a_scan_its_filter_cannot_take(scan: SlamScan) -> None:
    tally = _one("robot", "world", scan)
    _assert_clean(tally)
    assert tally.rejections == 1


def test_a_puzzle_agent_rejects_a_wrong_answer_before_counting_it() -> None:
    base = fuzz.base_case("puzzle")
    assert base.state.pending == "puzzle1-1" and base.state.phase == "awaiting_merge"
    tally = _one("puzzle", "coordinator", HelpResponse("puzzle1-1", "edit", "", edit={}))
    _assert_clean(tally)
    assert tally.rejections == 1


def test_a_puzzle_agent_rejects_a_hold_timeout_of_a_merge_unchanged() -> None:
    from bus_schema.events import HelpTimeout

    tally = _one("puzzle", "coordinator", HelpTimeout("puzzle1-1", "rerequest", "hold"))
    _assert_clean(tally)
    assert tally.rejections == 1


def test_map_edits_and_interventions_of_every_type_reach_the_coordinator_cleanly() -> None:
    """Well-typed edits of absurd size are rejected (outside the map), not rasterised."""
    for body in (FreeRegion(0, 0, 1 << 40, 1 << 40), DrawLine(0, 0, 0, 1 << 40)):
        iv = Intervention("e1", "coordinator", body, "supervisor")
        _assert_clean(_one("slam-coordinator", "supervisor", iv))
        _assert_clean(_one("console", "coordinator", iv))
    req = HelpRequest("robot-9", "robot", "pose_estimation", "n", 0.0, 1.0, "rerequest",
                      (1 << 64) - 1, True)  # a time-out past the end of time
    _assert_clean(_one("coordinator", "robot", req))
    far = Intervention("e2", "coordinator", DrawLine((1 << 64) - 1, 0, (1 << 64) - 1, 0),
                       "supervisor")  # beyond int64: no array can hold the end point
    _assert_clean(_one("slam-coordinator", "supervisor", far))


def test_a_session_start_whose_agent_kinds_are_not_a_map_is_ignored() -> None:
    from bus_schema.events import SessionStart

    start = SessionStart("full", 0, ("a",), {"agent_kinds": True})
    for kind in ("coordinator", "slam-coordinator", "console"):
        _assert_clean(_one(kind, "launcher", start))


@pytest.mark.parametrize("kind", ["sim-supervisor", "slam-supervisor"])
@pytest.mark.parametrize(("rows", "cols", "origin", "turns"), [
    (-10**9, 19, [0, 1], [0, 0, 0, 0, 0]),  # not rows x cols, turns of other length
    (1, 1, [51], [51]),  # not a permutation, not a quarter turn
    (6, 8, list(range(47, -1, -1)), [0] * 48),  # fine: accepted
])
def test_a_puzzle_truth_that_is_no_puzzle_is_rejected(kind: str, rows: int, cols: int,
                                                      origin: list[int], turns: list[int]
                                                      ) -> None:
    from bus_schema.puzzle import PuzzleTruth

    truth = PuzzleTruth("puzzle1", rows, cols, np.array(origin, np.int64),
                        np.array(turns, np.int64))
    tally = _one(kind, "launcher", truth)
    _assert_clean(tally)
    assert tally.rejections == (0 if rows == 6 else 1)
