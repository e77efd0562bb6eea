"""The coordinator's estimate of the supervisor's availability (present -> away ->
back), and the simulated supervisor's availability model."""

from __future__ import annotations

import itertools
from typing import Any

import pytest

from agents.supervisor.sim import SimSupervisor, away_spans, away_until
from bus_schema import Envelope
from bus_schema.events import (
    Error,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    SupervisorAvailability,
    TimerFired,
    TimerSet,
)
from coordinator.availability import Availability, AvailabilityConfigError
from coordinator.jisac import Coordinator
from tests.jisa_puzzle.test_coordinator import Feed, req

S = 1_000_000_000


def _kinds(out: list[Any]) -> list[str]:
    return [type(o).__name__ for o in out]


def _fire(f: Feed, timer_id: str, t: int) -> list[Any]:
    return f("coordinator", TimerFired(timer_id, t), t)


def test_an_unanswered_offer_past_its_patience_means_away_and_asking_goes_on() -> None:
    f = Feed(availability=True, absent_after_s=20.0)
    out = f("p1", req("p1-1", "p1", timeout_s=60), 0)
    presence = [o for o in out if isinstance(o, TimerSet) and o.timer_id == "presence:p1-1"]
    assert presence and presence[0].due_ns == 20 * S  # max(20 s, 4 x the 5 s prior)
    f("robot", req("robot-1", "robot", task="pose_estimation", strategy="wait"), 1 * S)
    f("p2", req("p2-1", "p2", timeout_s=60), 2 * S)
    out = _fire(f, "presence:p1-1", 20 * S)
    said = [o for o in out if isinstance(o, SupervisorAvailability)]
    assert [(o.supervisor, o.state) for o in said] == [("supervisor", "away")]
    assert "no answer to p1-1 in 20 s" in said[0].reason
    # the puzzles go on with their default; the stopped robot's request waits, offered
    closed = {o.request_id: o.outcome for o in out if isinstance(o, HelpTimeout)}
    assert closed == {"p1-1": "approve", "p2-1": "approve"}
    assert [o.request_id for o in out if isinstance(o, HelpRequest)] == ["robot-1"]
    # a request that can go on alone is closed at once while nobody is there
    out = f("p1", req("p1-2", "p1", timeout_s=60), 25 * S)
    assert _kinds(out) == ["HelpTimeout"] and out[0].outcome == "approve"
    assert f.state.counts["away_default:merge_approval"] == 3
    # the person answers: present again, and the next request is offered as before
    out = f("supervisor", HelpResponse("robot-1", "approve", "supervisor"), 30 * S)
    said = [o for o in out if isinstance(o, SupervisorAvailability)]
    assert [(o.state, o.reason) for o in said] == [("present", "answered robot-1")]
    out = f("p2", req("p2-2", "p2", timeout_s=60), 31 * S)
    assert "HelpRequest" in _kinds(out) and "HelpTimeout" not in _kinds(out)


def test_silences_in_a_row_mean_away_and_a_present_persons_silences_are_learned() -> None:
    a = Availability(enabled=True)
    assert a.silent_share() == pytest.approx(0.1)
    assert a.silences_for_away() == 3  # 0.1^3 < 0.001 <= 0.1^2
    assert not a.observe_close(answered=False)
    assert not a.observe_close(answered=False)
    assert not a.observe_close(answered=True)  # they were there: two let pass
    assert (a.closed_offers, a.silent_offers, a.streak) == (3, 2, 0)
    assert a.silent_share() == pytest.approx(3 / 13)
    assert a.silences_for_away() == 5  # a person who lets more pass needs more
    for _ in range(4):
        assert not a.observe_close(answered=False)
    assert a.observe_close(answered=False)


def test_time_outs_of_offers_count_as_silences_only_after_the_usual_answer_time() -> None:
    f = Feed(availability=True, absent_after_s=600.0)
    for i in range(3):
        t = i * 20 * S
        f("p1", req(f"p1-{i}", "p1", timeout_s=10), t)
        out = _fire(f, f"noresponse:p1-{i}", t + 10 * S)
    assert [(o.state, o.reason) for o in out if isinstance(o, SupervisorAvailability)] == \
        [("away", "3 offers in a row went unanswered")]
    # an offer that falls due as it is made tells nothing
    g = Feed(availability=True)
    g("p1", req("p1-1", "p1", timeout_s=10), 0)
    g("p2", req("p2-1", "p2", timeout_s=10), 0)  # queued behind p1-1
    _fire(g, "noresponse:p1-1", 10 * S)  # offers p2-1 at its own time-out
    _fire(g, "noresponse:p2-1", 10 * S)
    assert g.state.presence.streak == 1


def test_the_supervisor_may_say_it_steps_away_and_comes_back() -> None:
    f = Feed(availability=True)
    f("p1", req("p1-1", "p1"), 0)
    out = f("supervisor", SupervisorAvailability("supervisor", "away", "stepped away"), S)
    assert [(o.state, o.reason) for o in out if isinstance(o, SupervisorAvailability)] == \
        [("away", "stepped away")]
    assert [o.request_id for o in out if isinstance(o, HelpTimeout)] == ["p1-1"]
    out = f("supervisor", SupervisorAvailability("supervisor", "present", "back"), 2 * S)
    assert [o.state for o in out if isinstance(o, SupervisorAvailability)] == ["present"]
    # nobody else speaks for the supervisor
    out = f("p1", SupervisorAvailability("supervisor", "away"), 3 * S)
    assert isinstance(out[0], Error) and "cannot speak" in out[0].reason
    out = f("supervisor", SupervisorAvailability("someone", "away"), 3 * S)
    assert isinstance(out[0], Error)


def test_two_supervisors_are_away_only_when_both_are() -> None:
    f = Feed(availability=True, supervisors=["alice", "bob"])
    f("p1", req("p1-1", "p1"), 0)
    out = f("alice", SupervisorAvailability("alice", "away"), S)
    assert not [o for o in out if isinstance(o, HelpTimeout)]
    out = f("bob", SupervisorAvailability("bob", "away"), 2 * S)
    assert [o.request_id for o in out if isinstance(o, HelpTimeout)] == ["p1-1"]


def test_without_availability_a_coordinator_behaves_as_recorded_before() -> None:
    """Recordings made before the estimate: no presence timers, no subscription to
    availability, the same digest whatever the estimate's state would be."""
    f = Feed()
    out = f("p1", req("p1-1", "p1"), 0)
    assert not [o for o in out if isinstance(o, TimerSet) and o.timer_id.startswith("presence")]
    assert not any("availability" in k for k in Coordinator().subscriptions("s", "c", {}))
    assert any("availability" in k
               for k in Coordinator().subscriptions("s", "c", {"availability": True}))
    d = f.c.digest(f.state)
    f.state.presence.streak = 2
    assert f.c.digest(f.state) == d


@pytest.mark.parametrize("config, says", [
    ({"availability": "yes"}, "availability must be true or false"),
    ({"availability": True, "absent_after_s": 0}, "absent_after_s must be a number > 0"),
    ({"availability": True, "absent_factor": "x"}, "absent_factor must be a number > 0"),
    ({"availability": True, "away_belief": 1.5}, "away_belief must be below 1"),
])
def test_a_bad_availability_config_is_refused_naming_the_key(config: dict[str, Any],
                                                             says: str) -> None:
    with pytest.raises(AvailabilityConfigError, match=says):
        Coordinator().init("coordinator", config, 0)


# ------------------------------------------------------------ the simulated supervisor


def test_the_away_model_is_seeded_and_draws_from_its_own_stream() -> None:
    model = {"every_s": 60.0, "for_s": 20.0, "until_s": 600.0}
    a, b = away_spans(model, 7), away_spans(model, 7)
    assert a == b and a != away_spans(model, 8) and len(a) >= 2
    assert all(t0 < t1 for t0, t1 in a) and all(x[1] <= y[0] for x, y in itertools.pairwise(a))
    assert away_until(a, a[0][0]) == a[0][1] and away_until(a, a[0][1]) != a[0][1]
    sup = SimSupervisor()
    with_model = sup.init("supervisor", {"away": model}, 7)
    without = sup.init("supervisor", {}, 7)
    assert with_model.rng.random() == without.rng.random()  # the answers draw the same
    assert away_spans({"spans": [[10, 20]]}, 0) == ((10 * S, 20 * S),)
    with pytest.raises(ValueError, match="start < end"):
        away_spans({"spans": [[20, 10]]}, 0)


def _env(source: str, seq: int, t: int, body: Any) -> Envelope:
    return Envelope("s", source, seq, t, body)


def test_away_the_person_answers_when_back_and_says_so() -> None:
    sup = SimSupervisor()
    st = sup.init("supervisor", {"away": {"spans": [[10, 40]]}, "no_response_p": 0.0,
                                 "sa": False}, 0)
    r = req("p1-1", "p1", task="trim_approval")  # unjudged without a truth: approved
    st, _ = sup.step(st, _env("p1", 0, 12 * S, r))
    st, out = sup.step(st, _env("coordinator", 0, 12 * S, r))
    due = next(o for o in out if isinstance(o, TimerSet)).due_ns
    assert due >= 40 * S  # seen when back at the desk
    # the coordinator takes them to be away: once back they say they are there
    st, out = sup.step(st, _env("coordinator", 1, 30 * S,
                                SupervisorAvailability("supervisor", "away", "no answer")))
    assert [(o.timer_id, o.due_ns) for o in out if isinstance(o, TimerSet)] == \
        [("back", 40 * S + st.latency_min_ns)]
    st, out = sup.step(st, _env("supervisor", 0, 40 * S + st.latency_min_ns,
                                TimerFired("back", 40 * S + st.latency_min_ns)))
    assert [(o.state, o.reason) for o in out] == [("present", "back")]  # type: ignore[attr-defined]
    # taken to be away while there, they answer at once (after their shortest latency)
    st, out = sup.step(st, _env("coordinator", 2, 50 * S,
                                SupervisorAvailability("supervisor", "away", "silences")))
    assert [o.due_ns for o in out if isinstance(o, TimerSet)] == [50 * S + st.latency_min_ns]
    st, out = sup.step(st, _env("supervisor", 1, 60 * S, TimerFired("answer:p1-1", 60 * S)))
    assert isinstance(out[0], HelpResponse)


def test_an_intervention_ends_a_run_of_silences() -> None:
    """A person who deletes pieces while letting offers pass is there: two silences, an
    intervention, two more silences are not three in a row."""
    from bus_schema.events import AgentHello, Intervention
    from bus_schema.interventions import DeletePieces

    f = Feed(availability=True, absent_after_s=600.0)
    f("p1", AgentHello("p1", "puzzle", {}, 0, "v"), 0)
    for i in range(4):
        t = i * 20 * S
        f("p1", req(f"p1-{i}", "p1", timeout_s=10), t)
        out = _fire(f, f"noresponse:p1-{i}", t + 10 * S)
        assert not [o for o in out if isinstance(o, SupervisorAvailability)]
        if i == 1:
            f("supervisor", Intervention("iv1", "p1", DeletePieces(0, (1,))), t + 11 * S)
    assert f.state.presence.streak == 2 and f.state.presence.silent_offers == 2


def test_a_late_answer_brings_the_supervisor_back_and_timers_restart_from_then() -> None:
    f = Feed(availability=True, absent_after_s=20.0)
    f("robot", req("robot-1", "robot", task="pose_estimation", strategy="wait"), 0)
    f("p1", req("p1-1", "p1", timeout_s=60), S)
    out = _fire(f, "presence:robot-1", 20 * S)
    assert [o.state for o in out if isinstance(o, SupervisorAvailability)] == ["away"]
    # the person answers the merge that was closed for their absence: still a person
    out = f("supervisor", HelpResponse("p1-1", "approve", "supervisor"), 22 * S)
    assert [o.state for o in out if isinstance(o, SupervisorAvailability)] == ["present"]
    assert any(isinstance(o, Error) and "already" in o.reason for o in out)
    # the robot's request, still before them, gets its patience afresh from the return
    rearmed = [o for o in out if isinstance(o, TimerSet) and o.timer_id == "presence:robot-1"]
    assert rearmed and rearmed[0].due_ns == 42 * S
    # and its old timer, had it been due before, re-arms instead of taking them away
    assert [o.due_ns for o in _fire(f, "presence:robot-1", 30 * S)
            if isinstance(o, TimerSet)] == [42 * S]


def test_closed_requests_cancel_their_presence_timers() -> None:
    from bus_schema.events import TimerCancel

    f = Feed(availability=True)
    f("p1", req("p1-1", "p1"), 0)
    out = f("supervisor", HelpResponse("p1-1", "approve", "supervisor"), S)
    assert "presence:p1-1" in [o.timer_id for o in out if isinstance(o, TimerCancel)]


def test_the_silence_count_is_exact_at_the_prior() -> None:
    a = Availability(enabled=True)
    assert a.silences_for_away() == 3  # 0.1^3 = 0.001: not rounded up to 4
    assert Availability(enabled=True, away_belief=0.0009).silences_for_away() == 4


def test_overlapping_absences_are_one() -> None:
    spans = away_spans({"spans": [[10, 30], [20, 40], [50, 60]]}, 0)
    assert spans == ((10 * S, 40 * S), (50 * S, 60 * S))
    assert away_until(spans, 25 * S) == 40 * S
