"""Bounded intake of the node shell (docs/architecture.md, "Bounded intake"): inputs
refused by their length, an inbox whose known lane waits and whose stranger lane drops,
and decode-stage errors limited to one a second per source, each saying how many
rejections it stands for."""

from __future__ import annotations

import re
import threading
import time
from typing import Any

import numpy as np
import pytest

from agents.load.reducers import EchoSupervisor
from agents.runtime.intake import ErrorLimiter, Inbox
from agents.runtime.ports import OutputPort
from agents.runtime.shell import NodeShell, ShellConfig
from bus_schema import DEFAULT_MAX_MESSAGE_BYTES, Envelope, MessageTooLarge, decode, encode
from bus_schema.codec import head_bytes
from bus_schema.events import AgentBye, AgentSync, Clock, Error, HelpRequest, HelpResponse
from bus_schema.slam import SlamMapDelta

KEY = "jisa/s1/intruder/help_request"
SECOND = 10**9


def _shell(**cfg: Any) -> tuple[NodeShell, list[Envelope], list[int]]:
    now = [0]
    out: list[Envelope] = []
    shell = NodeShell(EchoSupervisor(), ShellConfig(session="s1", agent_id="sup", seed=1,
                                                    **cfg))
    shell.state = shell.reducer.init("sup", {}, 1)
    shell.port = OutputPort(None, "s1", "sup", on_emit=lambda env, data: out.append(env))
    shell.sync_port = OutputPort(None, "s1", "sup", prefix="jisa-ctl",
                                 on_emit=lambda env, data: out.append(env))
    shell.errors = ErrorLimiter(shell.cfg.error_interval_s, clock=lambda: now[0])
    return shell, out, now


def _errors(out: list[Envelope]) -> list[Error]:
    return [e.body for e in out if isinstance(e.body, Error)]


def _stands_for(error: Error) -> int:
    m = re.search(r"and (\d+) more rejected", error.reason)
    return 1 + int(m.group(1)) if m else 1


def _req(src: str, seq: int, stamp: int = 10) -> bytes:
    return encode(Envelope("s1", src, seq, stamp, HelpRequest(
        f"{src}{seq}", src, "t", "m", 0.0, 1.0, "wait", 0, True)))


def _boom() -> bytes:
    raise AssertionError("an oversized message was copied")


def test_decode_errors_are_limited_to_one_a_second_per_source() -> None:
    shell, out, now = _shell()
    for i in range(10_000):
        shell.handle(KEY, b"\xc1junk %d" % i)
    for i in range(3):
        shell.handle("jisa/s1/other/help_request", b"\xc1other %d" % i)
    first = _errors(out)
    assert len(first) == 2 and [_stands_for(e) for e in first] == [1, 1]
    assert first[0].rejected_key == KEY and "malformed message" in first[0].reason
    now[0] += SECOND // 2
    shell._intake_reports()
    assert len(_errors(out)) == 2  # not a second yet
    now[0] += SECOND // 2
    shell._intake_reports()
    errors = _errors(out)
    assert len(errors) == 4
    assert [_stands_for(e) for e in errors[2:]] == [9_999, 2]
    assert all(e.stage == "decode" for e in errors)
    assert sum(map(_stands_for, errors)) == shell.rejected == 10_003
    # The shell keeps working, and what is held back at the end is said before the bye.
    shell.handle("jisa/s1/asker/help_request", _req("asker", 1))
    assert isinstance(out[-1].body, HelpResponse)
    shell.handle(KEY, b"\xc1late")
    shell.handle(KEY, b"\xc1later")
    shell.finish()
    assert isinstance(out[-1].body, AgentBye) and out[-1].body.rejected == 10_005
    assert sum(map(_stands_for, _errors(out))) == 10_005


def test_oversized_message_is_refused_unread_with_a_clear_reason() -> None:
    shell, out, _ = _shell()
    assert shell.offer(KEY, DEFAULT_MAX_MESSAGE_BYTES + 1, _boom) == "refused"
    assert shell.offer(KEY, DEFAULT_MAX_MESSAGE_BYTES + 5, _boom) == "refused"
    assert shell._inbox.empty()
    shell._intake_reports()
    (error,) = _errors(out)
    assert error.error_type == "MessageTooLarge" and error.rejected_key == KEY
    assert f"exceeds the limit of {DEFAULT_MAX_MESSAGE_BYTES} bytes" in error.reason
    assert "refused unread" in error.reason and _stands_for(error) == 2
    assert shell.refused == shell.rejected == 2
    # The codec refuses by length too, before parsing, and the limit is configurable.
    with pytest.raises(MessageTooLarge):
        decode(b"\x00" * (DEFAULT_MAX_MESSAGE_BYTES + 1))
    with pytest.raises(MessageTooLarge):
        head_bytes(b"\x00" * (DEFAULT_MAX_MESSAGE_BYTES + 1))
    small, out2, _ = _shell(max_message_bytes=200)
    req = _req("asker", 1)
    assert len(req) > 200
    assert small.offer("jisa/s1/asker/help_request", len(req), lambda: req) == "refused"
    small._intake_reports()
    assert "exceeds the limit of 200 bytes" in _errors(out2)[0].reason


def test_the_largest_legitimate_messages_fit_the_default_limit() -> None:
    # The loop world's grid (821 x 1121): a keyframe (measured in recordings: 0.92 MB)
    # and the largest delta there can be, every cell listed (8.3 MB).
    n = 821 * 1121
    full = SlamMapDelta("global", 1, False, 0.0, 0.0, 0.05, 821, 1121,
                        np.arange(n, dtype=np.int64), np.zeros(n, np.int8))
    key = SlamMapDelta("global", 0, True, 0.0, 0.0, 0.05, 821, 1121,
                       np.zeros(0, np.int64), np.zeros(n, np.int8))
    for body in (full, key):
        data = encode(Envelope("s1", "coordinator", 1, 1, body))
        assert len(data) < DEFAULT_MAX_MESSAGE_BYTES / 1.5
        assert decode(data).body.rows == 821  # type: ignore[attr-defined]
    assert DEFAULT_MAX_MESSAGE_BYTES <= 16 << 20


def test_stranger_lane_drops_and_known_lane_waits() -> None:
    inbox = Inbox(known_messages=2, known_bytes=1000, stranger_messages=3,
                  stranger_bytes=100, wait_s=30.0)
    got = [inbox.offer(f"jisa/s/x/k{i}", 10, lambda: b"s" * 10, False, 10**6)
           for i in range(10)]
    assert got == ["queued"] * 3 + ["dropped"] * 7
    assert inbox.take_refusals()["x"].dropped == 7
    assert inbox.offer("jisa/s/y/k", 80, lambda: b"y" * 80, False, 10**6) == "dropped"
    assert [inbox.offer("jisa/s/a/k", 10, lambda: b"a", True, 10**6)
            for _ in range(2)] == ["queued", "queued"]
    results: list[str] = []
    waiter = threading.Thread(target=lambda: results.append(
        inbox.offer("jisa/s/a/k", 10, lambda: b"late", True, 10**6)))
    waiter.start()
    time.sleep(0.3)
    assert results == [] and inbox.waits == 1  # held back, not dropped
    inbox.put(("control", b""))  # the shell's own items bypass the lanes
    assert inbox.get(0.1)[0] == "jisa/s/x/k0"
    time.sleep(0.1)
    assert results == []  # a stranger leaving makes no room in the known lane
    order = [inbox.get(0.1)[1] for _ in range(4)]
    waiter.join(5)
    assert results == ["queued"] and inbox.overflows == 0
    assert order == [b"s" * 10, b"s" * 10, b"a", b"a"]
    assert [inbox.get(0.1)[0] for _ in range(2)] == ["control", "jisa/s/a/k"]
    # Full for longer than wait_s: taken in over the limit (never dropped) and counted.
    quick = Inbox(1, 1000, 1, 1000, wait_s=0.05)
    assert quick.offer("jisa/s/a/k", 1, lambda: b"1", True, 10**6) == "queued"
    assert quick.offer("jisa/s/a/k", 1, lambda: b"2", True, 10**6) == "queued"
    assert quick.overflows == 1 and quick.qsize() == 2
    # Closing releases a waiting callback.
    waiter = threading.Thread(target=lambda: results.append(
        inbox.offer("jisa/s/a/k", 10, lambda: b"x", True, 10**6)))
    inbox.offer("jisa/s/a/k", 10, lambda: b"a", True, 10**6)
    inbox.offer("jisa/s/a/k", 10, lambda: b"a", True, 10**6)
    waiter.start()
    time.sleep(0.1)
    inbox.close()
    waiter.join(5)
    assert results[-1] == "closed"


def test_a_junk_flood_leaves_the_inbox_bounded() -> None:
    shell, out, now = _shell()
    junk = b"\xc1" + b"j" * 1023
    statuses = [shell.offer(KEY, len(junk), lambda: junk) for _ in range(50_000)]
    queued = statuses.count("queued")
    assert queued == shell.cfg.stranger_messages
    assert shell._inbox.peak_bytes <= shell.cfg.stranger_bytes
    # The clock source is known: its events are never dropped.
    clock = encode(Envelope("s1", "launcher", 0, 5, Clock()))
    assert shell.offer("jisa/s1/launcher/clock", len(clock), lambda: clock) == "queued"
    while not shell._inbox.empty():
        shell.handle(*shell._inbox.get_nowait())
    shell._intake_reports()
    now[0] += 2 * SECOND
    shell._intake_reports()
    errors = _errors(out)
    assert len(errors) <= 4  # a first one and a summary per cause
    assert sum(map(_stands_for, errors)) == shell.rejected == 50_000
    assert {e.error_type for e in errors} == {"MalformedMessage", "InboxFull"}
    assert shell.dropped == 50_000 - queued


def test_a_valid_message_makes_its_source_known() -> None:
    shell, _, _ = _shell()
    assert "asker" not in shell.known and "launcher" in shell.known
    shell.handle("jisa/s1/asker/help_request", _req("asker", 1))
    assert "asker" in shell.known
    shell.handle(KEY, b"\xc1")
    assert "intruder" not in shell.known


def test_lockstep_counts_a_dropped_event_so_the_round_still_runs() -> None:
    shell, out, _ = _shell(lockstep=True, stranger_messages=1)
    first, second = _req("x", 1), _req("x", 2)
    key = "jisa/s1/x/help_request"
    assert shell.offer(key, len(first), lambda: first) == "queued"
    assert shell.offer(key, len(second), lambda: second) == "dropped"
    shell.handle(*shell._inbox.get_nowait())
    shell.handle("jisa/s1/launcher/clock", encode(Envelope(
        "s1", "launcher", 0, 20, Clock(round=0, expect={"sup": {"x": 2}}))))
    assert not any(isinstance(e.body, HelpResponse) for e in out)  # waiting for x's 2nd
    shell._intake_reports()
    responses = [e.body for e in out if isinstance(e.body, HelpResponse)]
    assert [r.request_id for r in responses] == ["x1"]
    assert any(isinstance(e.body, AgentSync) for e in out)
    assert shell.counts["x"] == 2 and "x" in shell.known
