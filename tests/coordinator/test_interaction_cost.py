"""The cost model of interaction and the queue order it gives the coordinator."""

from __future__ import annotations

from typing import Any

import pytest

from bus_schema.events import HelpRequest, HelpResponse
from coordinator.interaction_cost import CostConfigError, CostModel
from coordinator.jisac import Coordinator
from tests.jisa_puzzle.test_coordinator import Feed, req

S = 1_000_000_000


def _queue(**config: Any) -> Feed:
    """A coordinator whose supervisor is busy with a first request, with a puzzle merge,
    then a robot's pose request, then a headset's relocalisation queued behind it."""
    f = Feed(**config)
    f("p1", req("p1-1", "p1"), 0)  # offered at once
    f("p2", req("p2-1", "p2"), 1 * S)
    f("robot", req("robot-1", "robot", task="pose_estimation", strategy="wait"), 2 * S)
    f("arhmd", req("arhmd-1", "arhmd", blocking=False, task="hmd_relocalize",
                   strategy="wait"), 3 * S)
    return f


def test_arrival_policy_is_the_order_of_earlier_recordings() -> None:
    f = _queue()  # no queue_policy: what a recorded config without the key gets
    assert f.state.table.queue_order() == ["p1-1", "p2-1", "robot-1", "arhmd-1"]


def test_a_stopped_robot_goes_before_a_puzzle_merge() -> None:
    f = _queue(queue_policy="cost")
    # p1-1 is before the supervisor already; of the rest, the stopped agents go first
    assert f.state.table.queue_order() == ["robot-1", "arhmd-1", "p1-1", "p2-1"]
    out = f("supervisor", HelpResponse("p1-1", "approve", "supervisor"), 5 * S)
    offered = [o.request_id for o in out if isinstance(o, HelpRequest)]
    assert offered == ["robot-1"]  # before the older puzzle merge
    assert f.state.table.queue_order() == ["robot-1", "arhmd-1", "p2-1"]


def test_answer_times_are_learned_per_task_and_reorder_equal_costs() -> None:
    m = CostModel.from_config({"queue_policy": "cost", "prior_service_s": 5.0,
                               "prior_answers": 2})
    assert m.expected_service_s("merge_approval") == pytest.approx(5.0)
    for _ in range(8):
        m.service.observe("merge_approval", 1 * S)
    # (5 s x 2 + 8 x 1 s) / (2 + 8)
    assert m.expected_service_s("merge_approval") == pytest.approx(1.8)
    # trim and merge cost the same per second; merges are now answered faster
    assert m.index("merge_approval", True) > m.index("trim_approval", True)
    early_trim = m.key("trim_approval", True, 0, "p1", "t")
    late_merge = m.key("merge_approval", True, 9 * S, "p2", "m")
    assert late_merge < early_trim


def test_the_coordinator_learns_from_the_time_to_each_answer() -> None:
    f = Feed(queue_policy="cost")
    f("p1", req("p1-1", "p1"), 0)
    f("supervisor", HelpResponse("p1-1", "approve", "supervisor"), 3 * S)
    service = f.state.table.cost.service
    assert service.answers == {"merge_approval": 1}
    assert service.total_ns == {"merge_approval": 3 * S}


def test_an_undeclared_task_is_priced_by_whether_it_blocks() -> None:
    m = CostModel.from_config({"queue_policy": "cost"})
    assert m.cost_per_s("sample_soil", blocking=True) > m.cost_per_s("sample_soil", False)
    m = CostModel.from_config({"queue_policy": "cost", "wait_cost": {"sample_soil": 50}})
    assert m.cost_per_s("sample_soil", blocking=False) == 50.0


@pytest.mark.parametrize("config, says", [
    ({"queue_policy": "fastest"}, "queue_policy must be one of arrival, cost"),
    ({"wait_cost": [1, 2]}, "wait_cost must map task names"),
    ({"wait_cost": {"merge_approval": -1}}, "wait_cost['merge_approval'] must be"),
    ({"wait_cost": {"merge_approval": True}}, "wait_cost['merge_approval'] must be"),
    ({"prior_service_s": 0}, "prior_service_s must be a number > 0"),
    ({"prior_answers": "many"}, "prior_answers must be a number > 0"),
])
def test_a_bad_cost_config_is_refused_naming_the_key(config: dict[str, Any], says: str
                                                     ) -> None:
    with pytest.raises(CostConfigError, match=says.replace("[", r"\[").replace("]", r"\]")):
        Coordinator().init("coordinator", config, 0)


def test_the_arrival_policy_keeps_the_digest_of_earlier_code() -> None:
    """Recordings made before the cost model replay: their coordinator's heartbeat
    digests must not change (the learned answer times enter only the cost policy's)."""
    a, b = _queue(), _queue()
    b.state.table.cost.service.observe("merge_approval", S)
    assert a.c.digest(a.state) == b.c.digest(b.state)
    c, d = _queue(queue_policy="cost"), _queue(queue_policy="cost")
    d.state.table.cost.service.observe("merge_approval", S)
    assert c.c.digest(c.state) != d.c.digest(d.state)
