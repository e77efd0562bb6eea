"""The console's SLAM side without a bus or a browser: the global map from the
coordinator's deltas, pose and relocalisation answers, map edits, the headset's map
builder, the agents-alive list, and the binary map messages for the page."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from agents.grid.deltas import apply_delta
from agents.supervisor.console.protocol import (
    MapEdit,
    Mapper,
    ProtocolError,
    Respond,
    parse_message,
)
from agents.supervisor.console.reducer import ConsoleState, ConsoleSupervisor
from agents.supervisor.console.view import ImageCache, map_delta, map_keyframe, snapshot
from bus_schema import Envelope, Event
from bus_schema.events import (
    AgentBye,
    AgentHeartbeat,
    AgentHello,
    HelpRequest,
    HelpResponse,
    HelpTimeout,
    Intervention,
    SessionStart,
    offer_of,
)
from bus_schema.interventions import DrawLine, FreeRegion, HeadsetMapper, SetCells
from bus_schema.slam import SlamMapDelta, SlamPose, SlamTruth

ROWS, COLS = 20, 30  # x -2..-0.5, y -2..-1 at 0.05 m


class Feed:
    def __init__(self) -> None:
        self.r = ConsoleSupervisor()
        self.state: ConsoleState = self.r.init("supervisor", {}, 0)
        self.seq = 0
        self.t = 0

    def send(self, body: Event, source: str = "coordinator", wall_ns: int = 0) -> None:
        self.seq += 1
        self.t += 1_000_000
        self.state, out = self.r.step(self.state, Envelope("s", source, self.seq, self.t, body,
                                                           wall_ns=wall_ns))
        assert list(out) == []

    def act(self, action: object) -> tuple[list[Event], str | None]:
        self.state, out, why = self.r.act(self.state, action, self.t)  # type: ignore[arg-type]
        return out, why


def _delta(keyframe: bool, index: list[int], values: list[int], seq: int = 0) -> SlamMapDelta:
    return SlamMapDelta("global", seq, keyframe, -2.0, -2.0, 0.05, ROWS, COLS,
                        np.asarray(index, dtype=np.int64), np.asarray(values, dtype=np.int8))


def _with_map() -> Feed:
    f = Feed()
    f.send(_delta(True, [], [-1] * (ROWS * COLS)))
    return f


def _pose_request(rid: str = "robot-1") -> HelpRequest:
    return HelpRequest(rid, "robot", "pose_estimation", "n_eff_ratio", 0.4, 0.5, "wait", 0,
                       True, payload={"pose": [-1.5, -1.5, 0.1], "mean": [-1.5, -1.5, 0.1],
                                      "n_eff": 12.0, "particles": 30, "scan": 7})


def test_the_global_map_is_folded_from_keyframes_and_deltas() -> None:
    f = Feed()
    f.send(_delta(False, [3], [100]))  # a delta before any keyframe: logged, nothing kept
    assert f.state.slam.grid is None and f.state.log[-1]["level"] == "error"
    f.send(_delta(True, [], [-1] * (ROWS * COLS)))
    f.send(_delta(False, [3, COLS + 1], [100, 0], seq=1))
    f.send(_delta(False, [3], [0]), source="robot")  # only the coordinator's global layer
    g = f.state.slam.grid
    assert g is not None and g[0, 3] == 100 and g[1, 1] == 0 and f.state.slam.map_seq == 1
    snap = snapshot(f.state, f.t, ImageCache())
    assert snap["slam"]["geometry"] == {"x0": -2.0, "y0": -2.0, "delta": 0.05, "rows": ROWS,
                                        "cols": COLS}


def test_pose_answers_approve_or_correct_inside_the_map() -> None:
    f = _with_map()
    f.send(_pose_request(), "robot")
    f.send(offer_of(_pose_request()))
    assert f.act(Respond("robot-1", "decline")) == (
        [], "a pose_estimation request takes approve or edit, not decline")
    out, why = f.act(Respond("robot-1", "edit", {"y": 1, "x": 1, "turns": 0}))
    assert out == [] and why is not None and "is a pose {x, y, theta}" in why
    out, why = f.act(Respond("robot-1", "edit", {"x": 5.0, "y": -1.5, "theta": 0.0}))
    assert out == [] and why is not None and "off the map" in why
    out, why = f.act(Respond("robot-1", "edit", {"x": -1.23456, "y": -1.5, "theta": 7.0}))
    assert why is None
    assert out == [HelpResponse("robot-1", "edit", "supervisor",
                                edit={"x": -1.2346, "y": -1.5,
                                      "theta": round(7.0 - 2 * math.pi, 5)})]
    assert f.act(Respond("robot-1", "approve"))[1] == \
        "request robot-1 was already answered (edit): nothing sent"


def test_relocalisation_is_confirmed_or_placed_and_a_timed_out_one_refused() -> None:
    f = _with_map()
    req = HelpRequest("arhmd-1", "arhmd", "hmd_relocalize", "tracking", 0.0, 1.0, "wait", 0,
                      False, payload={"last_pose": [-1.0, -1.5, 0.0]})
    f.send(req, "arhmd")
    f.send(offer_of(req))
    assert f.act(Respond("arhmd-1", "approve"))[0] == [
        HelpResponse("arhmd-1", "approve", "supervisor")]
    req2 = HelpRequest(**{**req.__dict__, "request_id": "arhmd-2"})
    f.send(req2, "arhmd")
    f.send(offer_of(req2))
    f.send(HelpTimeout("arhmd-2", "timeout_default", "approve"))
    out, why = f.act(Respond("arhmd-2", "edit", {"x": -1.0, "y": -1.5, "theta": 0.0}))
    assert out == [] and why is not None and "timed out" in why


def test_map_edits_become_interventions_for_the_coordinator() -> None:
    f = Feed()
    assert f.act(MapEdit("line", r0=0, c0=0, r1=1, c1=1)) == (
        [], "no global map yet: nothing to edit")
    f = _with_map()
    out, why = f.act(MapEdit("free_region", r0=2, c0=3, r1=4, c1=29))
    assert why is None and len(out) == 1 and isinstance(out[0], Intervention)
    iv = out[0]
    assert (iv.intervention_id, iv.target, iv.body, iv.responder) == (
        "supervisor-iv1", "coordinator", FreeRegion(2, 3, 4, 29), "supervisor")
    (iv2,), _ = f.act(MapEdit("line", r0=0, c0=0, r1=19, c1=0))
    assert isinstance(iv2, Intervention) and iv2.body == DrawLine(0, 0, 19, 0)
    (iv3,), _ = f.act(MapEdit("cells", cells=((1, 2), (3, 4)), occupied=False))
    assert isinstance(iv3, Intervention) and isinstance(iv3.body, SetCells)
    assert iv3.body.cells.tolist() == [[1, 2], [3, 4]] and not iv3.body.occupied
    assert [e["id"] for e in f.state.slam.edits] == [f"supervisor-iv{k}" for k in (1, 2, 3)]
    before = f.r.digest(f.state), len(f.state.slam.edits)
    for bad in (MapEdit("free_region", r0=0, c0=0, r1=ROWS, c1=2),
                MapEdit("line", r0=0, c0=-1, r1=3, c1=3),
                MapEdit("cells", cells=((0, COLS),), occupied=True)):
        out, why = f.act(bad)
        assert out == [] and why is not None and "outside the 20x30 map" in why, why
    assert (f.r.digest(f.state), len(f.state.slam.edits)) == before


def test_the_map_builder_switch_goes_to_the_headset() -> None:
    f = _with_map()
    assert f.act(Mapper(True)) == ([], "no headset in this session: nothing sent")
    f.send(SessionStart("slam", 1, ("robot", "arhmd"),
                        {"agent_kinds": {"robot": "robot", "arhmd": "arhmd"}}), "launcher")
    (iv,), why = f.act(Mapper(False))
    assert why is None and isinstance(iv, Intervention)
    assert (iv.target, iv.body) == ("arhmd", HeadsetMapper(False))
    assert f.state.slam.mapper_on is False


def test_robot_estimate_and_headset_are_shown() -> None:
    f = _with_map()
    cov = np.diag([0.04, 0.01, 0.001])
    parts = np.array([[-1.51234, -1.6, 0.5], [-1.4, -1.65, 0.456789]])
    f.send(SlamPose(3, (-1.5, -1.6, 0.5), (-1.5, -1.6, 0.5), cov, 11.5, True, corrected=True,
                    particles=parts), "robot")
    f.send(SlamTruth(3, (-1.4, -1.6, 0.5), (-1.0, -1.2, 1.0)), "world")
    s = snapshot(f.state, f.t, ImageCache())["slam"]
    assert s["pose"]["pose"] == [-1.5, -1.6, 0.5] and s["pose"]["cov_xy"] == [0.04, 0.0, 0.01]
    # the particles reach the page, rounded (mm, 0.01 rad)
    assert s["pose"]["particles"] == [[-1.512, -1.6, 0.5], [-1.4, -1.65, 0.46]]
    assert s["headset"] == [-1.0, -1.2, 1.0] and s["seen_robot"] == [-1.4, -1.6, 0.5]
    assert "robot pose corrected" in f.state.log[-1]["text"]


def test_many_particles_are_thinned_and_none_is_empty() -> None:
    from agents.supervisor.console.slam_view import PARTICLES_SHOWN

    f = _with_map()
    many = np.column_stack([np.linspace(-1.9, -0.6, 2000), np.full(2000, -1.5),
                            np.zeros(2000)])
    f.send(SlamPose(4, (-1.5, -1.5, 0.0), (-1.5, -1.5, 0.0), np.eye(3) * 0.01, 9.0, True,
                    particles=many), "robot")
    shown = snapshot(f.state, f.t, ImageCache())["slam"]["pose"]["particles"]
    assert len(shown) == PARTICLES_SHOWN and shown[0] == [-1.9, -1.5, 0.0] and \
        shown[-1] == [-0.6, -1.5, 0.0]
    f.send(SlamPose(5, (-1.5, -1.5, 0.0), (-1.5, -1.5, 0.0), np.eye(3) * 0.01, 9.0, True),
           "robot")  # a v1 estimate: no particles
    assert snapshot(f.state, f.t, ImageCache())["slam"]["pose"]["particles"] == []


def test_agents_alive_silent_and_gone() -> None:
    f = Feed()
    f.send(SessionStart("slam", 1, ("robot", "world"), {"agent_kinds": {"robot": "robot"}}),
           "launcher")
    f.send(AgentHello("robot", "robot", {}, 1, "v"), "robot", wall_ns=10_000_000_000)
    f.send(AgentHeartbeat("d", 5, 7), "robot", wall_ns=11_000_000_000)
    f.send(AgentHello("world", "world", {}, 1, "v"), "world", wall_ns=10_000_000_000)
    f.send(AgentBye("completed", "d", 1, 1), "world", wall_ns=12_000_000_000)
    rev = f.state.revision
    agents = {a["id"]: a for a in snapshot(f.state, f.t, ImageCache(),
                                           wall_ns=12_500_000_000)["agents"]}
    assert agents["robot"]["status"] == "alive" and agents["robot"]["detail"] == "5 in, 7 out"
    assert agents["world"]["status"] == "gone" and "completed" in agents["world"]["detail"]
    agents = {a["id"]: a for a in snapshot(f.state, f.t, ImageCache(),
                                           wall_ns=15_000_000_000)["agents"]}
    assert agents["robot"]["status"] == "silent" and agents["robot"]["silent_s"] == 4.0
    assert f.state.revision == rev  # liveness alone does not count as news


def test_binary_map_messages_rebuild_the_grid() -> None:
    rng = np.random.default_rng(1)
    grid = rng.choice(np.array([-1, 0, 100], dtype=np.int8), size=(ROWS, COLS))
    key = map_keyframe(grid, 4)
    kind, rows, cols, seq, n = struct.unpack_from("<B3xIIiI", key)
    assert (kind, rows, cols, seq, n, len(key)) == (1, ROWS, COLS, 4, ROWS * COLS,
                                                    20 + ROWS * COLS)
    page = np.frombuffer(key, dtype=np.int8, offset=20).reshape(ROWS, COLS)
    new = grid.copy()
    new[5, 7], new[19, 29] = 100, 0
    index = np.flatnonzero(new.reshape(-1) != grid.reshape(-1))
    d = map_delta(new, index, 5)
    kind, rows, cols, seq, n = struct.unpack_from("<B3xIIiI", d)
    assert (kind, seq, n, len(d)) == (2, 5, index.size, 20 + 5 * index.size)
    idx = np.frombuffer(d, dtype="<i4", count=n, offset=20)
    vals = np.frombuffer(d, dtype=np.int8, count=n, offset=20 + 4 * n)
    assert np.array_equal(apply_delta(page, False, ROWS, COLS, idx.astype(np.int64), vals), new)


@pytest.mark.parametrize(("text", "why"), [
    ('{"op": "map_edit", "edit": "circle"}', "cells, line or free_region"),
    ('{"op": "map_edit", "edit": "cells", "cells": [], "occupied": true}', "list of 1..4096"),
    ('{"op": "map_edit", "edit": "cells", "cells": [[1, 2, 3]], "occupied": true}', "pairs"),
    ('{"op": "map_edit", "edit": "cells", "cells": [[1, 2]], "occupied": 1}', "'occupied'"),
    ('{"op": "map_edit", "edit": "line", "r0": 0, "c0": 0, "r1": 1}', "'c1' must be"),
    ('{"op": "mapper", "on": "yes"}', "'on' must be"),
    ('{"op": "respond", "request_id": "r", "decision": "edit", '
     '"edit": {"x": 1, "y": NaN, "theta": 0}}', "'y' must be a finite number"),
    ('{"op": "respond", "request_id": "r", "decision": "edit", '
     '"edit": {"x": 1, "y": 2}}', "needs 'edit'"),
])
def test_malformed_slam_messages(text: str, why: str) -> None:
    with pytest.raises(ProtocolError, match=why.replace("(", r"\(").replace(".", r"\.")):
        parse_message(text)


def test_well_formed_slam_messages() -> None:
    assert parse_message('{"op": "map_edit", "edit": "free_region", "r0": 9, "c0": 1, '
                         '"r1": 2, "c1": 5}') == MapEdit("free_region", (), False, 2, 1, 9, 5)
    assert parse_message('{"op": "map_edit", "edit": "cells", "cells": [[3, 1], [3, 1], '
                         '[0, 2]], "occupied": false}') == \
        MapEdit("cells", ((0, 2), (3, 1)), False)
    assert parse_message('{"op": "mapper", "on": true}') == Mapper(True)
    assert parse_message('{"op": "respond", "request_id": "r", "decision": "edit", '
                         '"edit": {"x": 1, "y": 2.5, "theta": -3}}') == \
        Respond("r", "edit", {"x": 1.0, "y": 2.5, "theta": -3.0})


def test_the_person_says_once_that_their_part_is_done() -> None:
    from agents.supervisor.console.protocol import Finish
    from bus_schema.slam import SlamFinished

    f = Feed()
    assert f.act(Finish()) == ([], "no SLAM session here: nothing to finish")
    f = _with_map()
    (done,), why = f.act(Finish())
    assert why is None and isinstance(done, SlamFinished) and "console" in done.detail
    assert f.act(Finish()) == ([], "you already said you are done: nothing sent")
    assert parse_message('{"op": "finish"}') == Finish()
    with pytest.raises(ProtocolError, match="nothing but 'op'"):
        parse_message('{"op": "finish", "now": 1}')


def test_the_walk_goes_out_when_every_waypoint_is_on_the_map() -> None:
    from agents.supervisor.console.protocol import Walk
    from bus_schema.slam import SlamWalk

    f = Feed()
    assert f.act(Walk(((-1.0, -1.5),))) == ([], "no global map yet: nowhere to walk")
    f = _with_map()
    out, why = f.act(Walk(((-1.0, -1.5), (9.0, -1.5))))
    assert out == [] and why == "waypoint (9.00, -1.50) is off the map: nothing sent"
    (walk,), why = f.act(Walk(((-1.0, -1.5), (-0.6, -1.1))))
    assert why is None and isinstance(walk, SlamWalk)
    assert walk.route.tolist() == [[-1.0, -1.5], [-0.6, -1.1]] and not walk.paused
    assert snapshot(f.state, f.t, ImageCache())["slam"]["walk"] == walk.route.tolist()
    assert parse_message('{"op": "walk", "route": [[1, 2.5]]}') == Walk(((1.0, 2.5),))
    for bad in ('{"op": "walk", "route": []}', '{"op": "walk", "route": [[1]]}',
                '{"op": "walk", "route": [[1, "a"]]}'):
        with pytest.raises(ProtocolError, match="walk"):
            parse_message(bad)


def test_an_unasked_pose_correction_goes_to_the_robot() -> None:
    from agents.supervisor.console.protocol import CorrectPoseAction
    from bus_schema.interventions import CorrectPose

    f = _with_map()
    assert f.act(CorrectPoseAction(-1.5, -1.5, 0.0)) == (
        [], "no robot estimate and map yet: nothing to correct")
    f.send(SlamPose(3, (-1.5, -1.6, 0.5), (-1.5, -1.6, 0.5), np.eye(3) * 0.01, 11.5, True),
           "robot")
    assert f.act(CorrectPoseAction(-1.5, 3.0, 0.0)) == (
        [], "the pose (-1.50, 3.00) is off the map: nothing sent")
    (iv,), why = f.act(CorrectPoseAction(-1.4, -1.55, -4.0))
    assert why is None and isinstance(iv, Intervention) and iv.target == "robot"
    assert iv.body == CorrectPose(-1.4, -1.55, round(-4.0 + 2 * math.pi, 5))
    assert parse_message('{"op": "correct_pose", "x": 1, "y": 2, "theta": 0.5}') == \
        CorrectPoseAction(1.0, 2.0, 0.5)
    with pytest.raises(ProtocolError, match="exactly x, y, theta"):
        parse_message('{"op": "correct_pose", "x": 1, "y": 2}')
