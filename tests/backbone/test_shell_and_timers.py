"""The node shell's logic without Zenoh: decode, reject, feed, stamp, timers."""

from __future__ import annotations

from typing import Any

from agents.load.reducers import Asker, EchoSupervisor
from agents.runtime.ports import OutputPort
from agents.runtime.shell import NodeShell, ShellConfig
from agents.runtime.timers import TimerTable
from bus_schema import Envelope, decode, encode
from bus_schema.events import Clock, Error, HelpRequest, HelpResponse, TimerFired, TimerSet


def _shell(reducer: Any, agent_id: str = "sup", error_interval_s: float = 1.0
           ) -> tuple[NodeShell, list[Envelope]]:
    out: list[Envelope] = []
    shell = NodeShell(reducer, ShellConfig(session="s1", agent_id=agent_id, seed=1,
                                           error_interval_s=error_interval_s))
    shell.state = reducer.init(agent_id, {}, 1)
    shell.port = OutputPort(None, "s1", agent_id, on_emit=lambda env, data: out.append(env))
    return shell, out


def _req(seq: int, rid: str) -> bytes:
    return encode(Envelope("s1", "asker", seq, 10 * seq, HelpRequest(
        rid, "asker", "t", "m", 0.0, 1.0, "wait", 0, True)))


def test_outputs_carry_causes_in_consumption_order() -> None:
    shell, out = _shell(EchoSupervisor())
    shell.handle("k", _req(3, "a"))
    shell.handle("k", _req(4, "b"))
    assert [e.seq for e in out] == [0, 1]
    assert out[0].causes == (("asker", 3),) and out[1].causes == (("asker", 4),)
    assert isinstance(out[1].body, HelpResponse) and out[1].body.request_id == "b"
    assert out[1].stamp_ns == 40  # logical time of the input, never the wall clock


def test_rejected_input_publishes_error_and_keeps_state() -> None:
    shell, out = _shell(EchoSupervisor(), error_interval_s=0)  # one error per rejection
    before = shell.reducer.digest(shell.state)
    shell.handle("jisa/s1/x/help_request", b"\x93\x01\x02")
    shell.handle("jisa/s1/x/help_request", _req(1, "a")[:-3])
    other = encode(Envelope("s2", "asker", 1, 0, HelpRequest("r", "a", "t", "m", 0, 1, "wait",
                                                             0, True)))
    shell.handle("jisa/s1/x/help_request", other)
    assert [type(e.body) for e in out] == [Error, Error, Error]
    assert all(e.body.stage == "decode" for e in out)  # type: ignore[attr-defined]
    assert "session" in out[2].body.reason  # type: ignore[attr-defined]
    assert shell.reducer.digest(shell.state) == before
    assert shell.rejected == 3 and shell.inputs_consumed == 0
    # and it keeps working
    shell.handle("k", _req(2, "b"))
    assert isinstance(out[-1].body, HelpResponse)


def test_timer_table_order_cancel_rearm() -> None:
    t = TimerTable()
    t.set("a", 30)
    t.set("b", 10)
    t.set("c", 10)
    t.set("d", 50)
    t.cancel("d")
    t.set("a", 20)  # re-armed earlier
    assert t.due(5) == []
    assert [x[0] for x in t.due(25)] == ["b", "c", "a"]
    assert t.due(100) == [] and len(t) == 0


class _TimerAgent:
    kind = "timer-test"
    wants_clock = False

    def init(self, agent_id: str, config: Any, seed: int) -> list[str]:
        return []

    def subscriptions(self, session: str, agent_id: str, config: Any) -> list[str]:
        return []

    def step(self, state: list[str], event: Envelope) -> tuple[list[str], list[Any]]:
        if isinstance(event.body, HelpRequest):
            return state, [TimerSet("t-" + event.body.request_id, event.stamp_ns + 100)]
        if isinstance(event.body, TimerFired):
            state.append(event.body.timer_id)
        return state, []

    def digest(self, state: list[str]) -> str:
        return ",".join(state)


def test_timers_fire_as_recorded_input_events_on_the_clock() -> None:
    shell, out = _shell(_TimerAgent(), "ag")
    shell.handle("k", _req(1, "x"))  # stamp 10 -> timer due at 110
    clock = lambda t: encode(Envelope("s1", "launcher", t, t, Clock()))  # noqa: E731
    shell.handle("k", clock(100))
    assert shell.state == []
    shell.handle("k", clock(110))
    assert shell.state == ["t-x"]
    fired = [e for e in out if isinstance(e.body, TimerFired)]
    assert len(fired) == 1 and fired[0].source == "ag"
    # The fired timer is an input: the next output lists it among its causes.
    shell.handle("k", _req(2, "y"))
    assert fired[0].id in out[-1].causes
    assert decode(encode(out[-1])).causes == out[-1].causes


def test_asker_and_echo_are_deterministic() -> None:
    a1, a2 = Asker(), Asker()
    s1, s2 = a1.init("asker", {"period_s": 0.1}, 0), a2.init("asker", {"period_s": 0.1}, 0)
    for t in range(0, 10**9, 5 * 10**7):
        env = Envelope("s", "launcher", t, t, Clock())
        s1, o1 = a1.step(s1, env)
        s2, o2 = a2.step(s2, env)
        assert o1 == o2
    assert s1.asked == 10 and a1.digest(s1) == a2.digest(s2)


def test_lockstep_feeds_a_round_in_stamp_source_seq_order() -> None:
    runs = []
    for order in ([0, 1, 2, 3], [3, 1, 0, 2], [2, 3, 1, 0]):
        shell, out = _shell(EchoSupervisor())
        shell.cfg.lockstep = True
        shell.sync_port = OutputPort(None, "s1", "sup")
        reqs = [encode(Envelope("s1", src, seq, 5, HelpRequest(f"{src}{seq}", src, "t", "m",
                                                                0.0, 1.0, "wait", 0, True)))
                for src, seq in (("a", 1), ("a", 2), ("b", 1), ("c", 7))]
        for i in order:
            shell.handle("k", reqs[i])
        assert out == [] and shell.received == 4  # buffered until the round marker
        late = encode(Envelope("s1", "z", 1, 6, HelpRequest("late", "z", "t", "m", 0.0, 1.0,
                                                            "wait", 0, True)))
        shell.handle("k", late)  # produced in the marker's own round: waits for the next
        shell.handle("k", encode(Envelope("s1", "launcher", 0, 6, Clock(round=0))))
        runs.append([e.body.request_id for e in out])  # type: ignore[attr-defined]
    assert runs[0] == runs[1] == runs[2] == ["a1", "a2", "b1", "c7"]
    assert all(e.stamp_ns == 6 for e in out)  # outputs carry the marker time
    shell.handle("k", encode(Envelope("s1", "launcher", 1, 7, Clock(round=1))))
    assert out[-1].body.request_id == "late"  # type: ignore[attr-defined]


def test_an_envelope_that_names_another_source_than_its_key_is_not_believed() -> None:
    """A peer that publishes on its own key but signs as the supervisor (or on the
    supervisor's key as someone else) is refused with one line; the state is kept."""
    shell, out = _shell(EchoSupervisor(), error_interval_s=0)
    forged = _req(1, "a")  # source "asker"
    shell.handle("jisa/s1/mallory/help_request", forged)
    assert [type(e.body) for e in out] == [Error]
    assert "from 'asker' published on 'mallory'" in out[0].body.reason  # type: ignore[attr-defined]
    assert shell.inputs_consumed == 0
    shell.handle("jisa/s1/asker/help_request", forged)  # on its own key: believed
    assert isinstance(out[-1].body, HelpResponse)
