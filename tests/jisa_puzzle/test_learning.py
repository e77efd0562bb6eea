"""Learning from answers: the puzzle agent's learned profile of the supervisor moves
its asking rule, is part of its state, and starts from the profile in its config."""

from __future__ import annotations

import pytest

from agents.interaction.profile import PRIOR_RATE, AnswerProfile
from agents.puzzle.jisa_agent import PuzzleAgent
from bus_schema.events import HelpRequest, HelpResponse, HelpTimeout
from tests.jisa_puzzle.helpers import AgentFeed


def _asks(feed: AgentFeed, decision: str, n: int) -> int:
    """Answer up to `n` merge requests with `decision`; how many came."""
    out = feed.task()
    asked = 0
    while asked < n:
        req = next((o for o in out if isinstance(o, HelpRequest)), None)
        if req is None or req.task != "merge_approval":
            return asked
        asked += 1
        out = feed.send(HelpResponse(req.request_id, decision, "supervisor"))
    return asked


def test_a_supervisor_who_approves_everything_is_asked_less_and_less() -> None:
    # the paper's rule with every merge below the threshold: all are asked at first
    plain = AgentFeed(sc_threshold=9.0, sure_score=0.0)
    learning = AgentFeed(sc_threshold=9.0, sure_score=0.0, learn_from_answers=True)
    assert _asks(plain, "approve", 30) == 30
    asked = _asks(learning, "approve", 30)
    assert asked < 30  # the threshold fell with every approval
    profile = learning.state.learned
    assert profile is not None and profile.tasks["merge_approval"].changed == 0
    assert profile.change_rate("merge_approval") < 0.5


def test_declines_keep_the_agent_asking() -> None:
    learning = AgentFeed(sc_threshold=9.0, sure_score=0.0, learn_from_answers=True)
    assert _asks(learning, "decline", 20) == 20


def test_time_outs_teach_nothing_and_the_profile_is_part_of_the_state() -> None:
    f = AgentFeed(sc_threshold=9.0, sure_score=0.0, learn_from_answers=True)
    out = f.task()
    req = next(o for o in out if isinstance(o, HelpRequest))
    before = f.agent.digest(f.state)
    f.send(HelpTimeout(req.request_id, "timeout_default", "approve"))
    assert f.state.learned is not None and f.state.learned.tasks == {}
    g = AgentFeed(sc_threshold=9.0, sure_score=0.0, learn_from_answers=True)
    out = g.task()
    req = next(o for o in out if isinstance(o, HelpRequest))
    g.send(HelpResponse(req.request_id, "approve", "supervisor"))
    assert g.state.learned is not None and g.state.learned.tasks["merge_approval"].asked == 1
    assert before != g.agent.digest(g.state)


def test_the_starting_profile_comes_from_the_config() -> None:
    p = AnswerProfile("alice")
    for _ in range(40):
        p.update("merge_approval", changed=False)
    f = AgentFeed(sc_threshold=9.0, sure_score=0.0, learn_from_answers=True,
                  profile=p.to_json())
    assert f.state.learned is not None and f.state.learned.to_json() == p.to_json()
    # told of 40 approvals, it asks about fewer merges from the start
    fresh = AgentFeed(sc_threshold=9.0, sure_score=0.0, learn_from_answers=True)
    assert _asks(f, "approve", 30) < _asks(fresh, "approve", 30)
    with pytest.raises(ValueError, match="profile: profile version 9"):
        PuzzleAgent().init("puzzle1", {"learn_from_answers": True,
                                       "profile": {"jisa_profile": 9}}, 0)


def test_the_expected_cost_rule_scales_its_probability_by_the_calibration() -> None:
    p = AnswerProfile()
    assert p.change_rate("merge_approval") == PRIOR_RATE  # no evidence: no change
    for _ in range(10):
        p.update("merge_approval", changed=False, predicted=0.5)
    assert p.calibration("merge_approval") == pytest.approx(2 / (2 + 4.3763), rel=1e-3)
