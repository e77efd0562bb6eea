"""The pieces of a restart from the log: the resume point the launcher writes, the
history a new process reads, and the port that checks a rebuild against the recorded
outputs instead of publishing them again."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agents.runtime.ports import OutputPort
from agents.runtime.resume import History, ResumeError, ResumePoint
from bus_schema import Envelope
from bus_schema.events import AgentHeartbeat, AgentHello, Clock, Error, TimerSet

S = "s"


def env(source: str, seq: int, body: object, stamp: int = 0,
        causes: tuple[tuple[str, int], ...] = ()) -> Envelope:
    return Envelope(S, source, seq, stamp, body, causes=causes)  # type: ignore[arg-type]


def point(tmp: Path, **kw: object) -> ResumePoint:
    base = {"recording": str(tmp / "r.mcap"), "published": 3, "counts": {"p": 2},
            "marker_ns": 100, "marker_round": 1}
    f = tmp / "resume.json"
    f.write_text(json.dumps({**base, **kw}))
    return ResumePoint.read(f)


def test_the_resume_point_round_trips_and_bad_ones_are_refused(tmp_path: Path) -> None:
    p = point(tmp_path)
    (tmp_path / "again.json").write_text(json.dumps(p.to_json()))
    assert ResumePoint.read(tmp_path / "again.json") == p
    for text, says in [("{", "not JSON"), ("{}", "malformed"),
                       (json.dumps({**p.to_json(), "counts": {"p": -1}}), "counts must map"),
                       (json.dumps({**p.to_json(), "published": 0}), "published nothing")]:
        (tmp_path / "bad.json").write_text(text)
        with pytest.raises(ResumeError, match=says) as exc:
            ResumePoint.read(tmp_path / "bad.json")
        assert "\n" not in str(exc.value)
    with pytest.raises(ResumeError, match="cannot read"):
        ResumePoint.read(tmp_path / "none.json")


def test_the_history_says_what_the_recording_still_lacks(tmp_path: Path) -> None:
    p = point(tmp_path)
    h = History("a", "launcher")
    assert h.missing(p) == "3 of its own 3 events (first seq 0)"
    h.own = {i: env("a", i, TimerSet("t", 1)) for i in range(3)}
    assert h.missing(p) == "events of p (2 more)"
    h.inputs = [env("p", 0, TimerSet("x", 1)), env("p", 1, AgentHello("p", "k", {}, 0, "v"))]
    assert h.missing(p) == "events of p (1 more)"  # a hello is not counted
    h.rejected = {"p": 1}  # quarantined by the recorder: received and counted all the same
    assert h.missing(p) == "the round marker at 100 ns (round 1)"
    h.inputs.append(env("launcher", 0, Clock(round=1), stamp=100))
    assert h.missing(p) is None
    # a hello no recorded output names as a cause never reached the agent: not fed
    assert [e.seq for e in h.in_feed_order() if e.source == "p"] == [0]


def test_a_rebuild_is_checked_against_the_recorded_outputs() -> None:
    recorded = {0: env("a", 0, TimerSet("t", 5), stamp=1, causes=(("p", 0),)),
                1: env("a", 1, AgentHeartbeat("d", 1, 1), stamp=1, causes=(("p", 1),)),
                2: env("a", 2, Error(stage="decode", error_type="E", reason="r")),
                3: env("a", 3, TimerSet("u", 6), stamp=2, causes=(("p", 2),))}
    port = OutputPort(None, S, "a")
    port.replay(recorded, 4)
    port.consumed(("p", 0))
    assert port.emit(TimerSet("t", 5), 1).seq == 0
    # the heartbeat and the intake's error were placed by wall time: passed over, with
    # the inputs the heartbeat named
    port.consumed(("p", 1))
    port.consumed(("p", 2))
    assert port.emit(TimerSet("u", 6), 2).seq == 3
    port.end_replay()
    assert port.published == 4
    assert port.emit(TimerSet("v", 7), 3).seq == 4  # published from here on

    port = OutputPort(None, S, "a")
    port.replay(recorded, 4)
    port.consumed(("p", 0))
    with pytest.raises(ResumeError, match="diverged at output seq 0: the body differs"):
        port.emit(TimerSet("t", 9), 1)

    port = OutputPort(None, S, "a")
    port.replay(recorded, 4)
    with pytest.raises(ResumeError, match="the causes differs"):
        port.emit(TimerSet("t", 5), 1)

    port = OutputPort(None, S, "a")
    port.replay(recorded, 4)
    port.consumed(("p", 0))
    port.emit(TimerSet("t", 5), 1)
    # it stopped before the heartbeat's inputs: the dead process had consumed more
    with pytest.raises(ResumeError, match=r"output seq 1 \(agent.heartbeat\) of the dead "
                                          r"process consumed inputs the rebuild did not"):
        port.end_replay()
    port = OutputPort(None, S, "a")
    port.replay(recorded, 4)
    for i in range(3):
        port.consumed(("p", i))
        if i == 0:
            port.emit(TimerSet("t", 5), 1)
    with pytest.raises(ResumeError, match=r"ended before output seq 3 \(timer.set\) of "
                                          r"the 4 the dead process published"):
        port.end_replay()
