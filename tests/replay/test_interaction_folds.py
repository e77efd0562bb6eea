"""Folds of a recording about the supervisor's time: waits, busy time, absences, and
the answer profile written back after a session."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from agents.interaction.profile import AnswerProfile, ProfileError
from bus_schema import Envelope
from bus_schema.events import HelpRequest, HelpResponse, HelpTimeout, SupervisorAvailability
from coordinator.session.profiles import read_profile, write_profile
from recorder.availability import availability_summary
from recorder.profile_fold import learned_profile
from recorder.request_waits import supervisor_busy_s, union_ns, wait_table
from tests.jisa_puzzle.test_coordinator import req

S = 1_000_000_000


class Log:
    def __init__(self) -> None:
        self.events: list[Envelope] = []
        self.seq: dict[str, int] = {}

    def __call__(self, source: str, t_s: float, body: Any) -> None:
        seq = self.seq.get(source, 0)
        self.seq[source] = seq + 1
        self.events.append(Envelope("s", source, seq, int(t_s * S), body))


def _session() -> Log:
    log = Log()
    a = req("p1-1", "p1")
    b = req("robot-1", "robot", task="pose_estimation", strategy="wait")
    log("p1", 0, a)
    log("coordinator", 0, a)
    log("robot", 1, b)
    log("coordinator", 2, HelpResponse("p1-1", "decline", "supervisor"))
    log("coordinator", 2, b)
    log("coordinator", 5, HelpResponse("robot-1", "approve", "supervisor"))
    log("coordinator", 6, SupervisorAvailability("supervisor", "away", "silences"))
    c = req("p1-2", "p1")
    log("p1", 7, c)
    log("coordinator", 7, HelpTimeout("p1-2", "timeout_default", "approve"))
    log("coordinator", 9, SupervisorAvailability("supervisor", "present", "back"))
    return log


def test_waits_busy_time_and_absences() -> None:
    events = _session().events
    waits = wait_table(events)
    assert waits["p1:merge_approval"] == {"requests": 2, "median_wait_s": 1.0,
                                          "max_wait_s": 2.0}
    assert waits["robot:pose_estimation"]["median_wait_s"] == 4.0
    assert supervisor_busy_s(events, ("robot",)) == 3.0  # offered at 2, answered at 5
    assert supervisor_busy_s(events, ("p1", "robot")) == 5.0
    assert union_ns([(0, 2), (1, 3), (5, 6)]) == 4
    av = availability_summary(events)
    assert av["away_s"] == 3.0 and av["closed_while_away"] == 1
    assert av["away"]["supervisor"] == [{"start_s": 6.0, "end_s": 9.0, "reason": "silences",
                                         "back": "back"}]


def test_the_folds_do_not_depend_on_the_order_of_arrival_across_sources() -> None:
    """The recorder records in order of arrival; a coordinator's small close can come
    in before the requester's large request (as on CI: a request closed at once for the
    supervisor's absence read as open). Moving every request after its close changes
    no fold."""
    from recorder.puzzle_summary import interaction_counts

    events = _session().events
    late = [e for e in events if isinstance(e.body, HelpRequest) and e.source != "coordinator"]
    moved = [e for e in events if e not in late] + late
    assert wait_table(moved) == wait_table(events)
    for who in (("robot",), ("p1", "robot")):
        assert supervisor_busy_s(moved, who) == supervisor_busy_s(events, who)
    rows, busy = interaction_counts(moved, ["p1"])
    assert (rows["p1"]["requests"], rows["p1"]["declined"], rows["p1"]["timed_out"],
            rows["p1"]["open"]) == (2, 1, 1, 0)
    assert (rows, busy) == interaction_counts(events, ["p1"])


def test_the_profile_learns_the_answers_in_recorded_order() -> None:
    events = _session().events
    start = AnswerProfile("alice")
    learned = learned_profile(events, start)
    assert start.tasks == {}  # the start is not touched
    merge, pose = learned.tasks["merge_approval"], learned.tasks["pose_estimation"]
    assert (merge.asked, merge.changed) == (1.0, 1.0)  # a decline changes the default
    assert (pose.asked, pose.changed) == (1.0, 0.0)  # time-outs teach nothing
    again = learned_profile(events, learned)
    assert again.tasks["merge_approval"].asked == pytest.approx(1 + learned.forget)


def test_a_declined_pose_is_kept_so_only_an_edit_counts_as_a_change() -> None:
    """The robot goes on with its own estimate on a decline as on an approval: the
    profile written back counts what the robot itself learns."""
    log = Log()
    for k, decision in enumerate(("decline", "approve", "edit")):
        r = req(f"robot-{k}", "robot", task="pose_estimation", strategy="wait")
        log("robot", k, r)
        log("coordinator", k, HelpResponse(f"robot-{k}", decision, "supervisor"))
    pose = learned_profile(log.events, AnswerProfile("alice", forget=1.0)).tasks[
        "pose_estimation"]
    assert (pose.asked, pose.changed) == (3.0, 1.0)


def test_a_person_who_approves_everything_has_a_falling_change_rate() -> None:
    p = AnswerProfile()
    assert p.change_rate("merge_approval") == 0.5 and p.calibration("merge_approval") == 1
    for _ in range(40):
        p.update("merge_approval", changed=False, predicted=0.3)
    assert p.change_rate("merge_approval") < 0.1
    assert p.calibration("merge_approval") < 0.3  # it predicted declines that never came


def test_the_profile_file_round_trips_and_bad_ones_are_refused(tmp_path: Path) -> None:
    p = AnswerProfile("alice")
    p.update("merge_approval", changed=True, predicted=0.4)
    f = tmp_path / "alice.json"
    write_profile(f, p)
    assert read_profile(f) == p
    for text, says in [
        ("{", "not JSON"),
        ("[]", "a profile is a JSON object"),
        (json.dumps({"jisa_profile": 2, "supervisor": "a"}), "written by another version"),
        (json.dumps({"jisa_profile": 1}), "names no supervisor"),
        (json.dumps({"jisa_profile": 1, "supervisor": "a", "forget": 0}), "forget must be"),
        (json.dumps({"jisa_profile": 1, "supervisor": "a",
                     "tasks": {"m": {"asked": -1}}}), "asked must be a number >= 0"),
        (json.dumps({"jisa_profile": 1, "supervisor": "a",
                     "tasks": {"m": {"asked": 1, "changed": 2}}}), "more answers changed"),
    ]:
        f.write_text(text)
        with pytest.raises(ProfileError, match=says) as exc:
            read_profile(f)
        assert "\n" not in str(exc.value) and str(f) in str(exc.value)


def test_the_slam_summary_counts_only_the_slam_agents_requests() -> None:
    """In the full session the puzzles ask too: their requests are not the robot's."""
    from recorder.slam_summary import slam_summary

    log = Log()
    log("puzzle1", 0, req("puzzle1-1", "puzzle1"))
    log("robot", 1, req("robot-1", "robot", task="map_area", blocking=False,
                        strategy="hold_and_continue"))
    log("arhmd", 2, req("arhmd-1", "arhmd", task="hmd_relocalize", strategy="wait"))
    s = slam_summary(log.events)
    assert s["requests"] == {"map_area": 1, "hmd_relocalize": 1}
    assert set(s["request_waits"]) == {"robot:map_area", "arhmd:hmd_relocalize"}


def test_the_profile_written_back_holds_what_the_learning_agents_learn_from() -> None:
    from bus_schema.events import AgentHello

    log = _session()
    log.events.insert(0, Envelope("s", "p1", 99, 0, AgentHello("p1", "puzzle", {}, 0, "v")))
    log.events.insert(0, Envelope("s", "robot", 99, 0, AgentHello("robot", "robot", {}, 0,
                                                                  "v")))
    learned = learned_profile(log.events, AnswerProfile("alice"),
                              learns={"puzzle": {"merge_approval"}})
    assert set(learned.tasks) == {"merge_approval"}  # not the robot's pose request
    # what `jisa launch --profile` writes: each kind's own tasks (a robot's map-area
    # answer teaches it nothing)
    from coordinator.session.profiles import LEARNED_TASKS

    log("robot", 10, req("robot-2", "robot", task="map_area", blocking=False,
                         strategy="hold_and_continue"))
    log("coordinator", 11, HelpResponse("robot-2", "approve", "supervisor"))
    written = learned_profile(log.events, AnswerProfile("alice"), LEARNED_TASKS)
    assert set(written.tasks) == {"merge_approval", "pose_estimation"}


def test_a_pose_request_closed_without_an_answer_ends_the_robots_wait() -> None:
    """The robot goes on with its own estimate when its pose request times out (or is
    closed for the supervisor's absence): its scans after that are scored again."""
    import numpy as np

    from bus_schema.slam import SlamPose, SlamTruth
    from recorder.slam_summary import slam_summary

    log = Log()
    pose_req = req("robot-1", "robot", task="pose_estimation")
    for k in range(10):
        p = (0.1 * k, 0.0, 0.0)
        log("world", k, SlamTruth(k, p, (0.0, 0.0, 0.0)))
        log("robot", k, SlamPose(k, p, p, np.zeros((3, 3)), 10.0, True))
        if k == 3:
            log("robot", k, pose_req)
        if k == 5:
            log("coordinator", k, HelpTimeout("robot-1", "timeout_default", "approve"))
    s = slam_summary(log.events)
    assert s["scans_waiting_for_pose"] == 2  # scans 4 and 5, while it waited
    assert s["scans"] == 8
