"""Delivery across processes, bursts, crashes and isolation on a real Zenoh bus."""

from __future__ import annotations

import contextlib
import json
import os
import re
import subprocess
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from agents.runtime.bus import BusConfig, liveliness_key, open_session, reliable_publisher
from bus_schema import DEFAULT_MAX_MESSAGE_BYTES, decode, decode_header, key_expr
from bus_schema.events import Clock, Error, LoadSample
from coordinator.session.processes import cli_command
from recorder.reader import iter_recorded, scan

from .harness import BusHarness

pytestmark = pytest.mark.integration


def _kinds(path: Path) -> Counter[tuple[str, str]]:
    return Counter((r.envelope.source, r.envelope.kind) for r in iter_recorded(path))


def _burst(tmp_path: Path, events: int) -> None:
    """`jisa bench bus` in a process of its own: two publishers, the recorder and the
    echo responder, each a process; every event recorded, none lost or reordered."""
    figures = tmp_path / "bench.json"
    done = subprocess.run(cli_command("bench", "bus", "--events", str(events),
                                      "--publishers", "2", "--size", "100", "--rtt-samples",
                                      "20", "--out", str(tmp_path / "run"), "--json",
                                      str(figures)),
                          capture_output=True, text=True, timeout=800)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(figures.read_text())
    assert result["lost"] == 0 and result["gaps"] == 0
    assert result["recorded"] == result["published"] == events
    assert result["publisher_exit_codes"] == [0, 0]
    assert result["rtt_samples"] == 20
    with open(result["mcap"], "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    counts = {summary.channels[c].topic: n
              for c, n in summary.statistics.channel_message_counts.items()}
    samples = {t: n for t, n in counts.items() if t.endswith("/load_sample")}
    assert sorted(samples.values()) == [events // 2, events // 2]


def test_burst_of_20k_events_across_processes_loses_nothing(tmp_path: Path) -> None:
    # 3 MB in a few seconds: far more than the transport queues hold, so the publishers
    # are held back by the slower recorder (congestion control BLOCK) all along.
    _burst(tmp_path, 20_000)


# A 200k burst (30 MB) sometimes stalls in the Zenoh routing hop: 4 of 9 runs on
# the 2-core machine (zenoh 1.10.2, the newest), the recorder then took in the last
# few thousand events at about one per second, with nothing lost, the recorder idle
# and no bytes queued in the sockets, so they must have sat in the hub process.
# `jisa bench bus` measures it (docs/benchmarks.md); JISA_STRESS=1 runs it here.
@pytest.mark.skipif(os.environ.get("JISA_STRESS") != "1",
                    reason="the 200k burst stalls in Zenoh now and then; JISA_STRESS=1 runs it")
@pytest.mark.timeout(900)
def test_burst_of_200k_events_across_processes_loses_nothing(tmp_path: Path) -> None:
    _burst(tmp_path, 200_000)


def test_an_agents_token_means_it_already_listens(bus: BusHarness) -> None:
    # The launcher and this harness start the clock once every agent's liveliness token
    # is visible: a tick published then must reach the agent. Here the token's arrival
    # is observed on the hub, and at that moment the clock already has a subscriber.
    # (With the token declared before the subscriptions this saw False: the first tick
    # of a run could reach no one, and a survivor was recorded one burst short.)
    clock = bus.clock.publisher(Clock.STREAM)
    seen: list[bool] = []

    def on_token(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen.append(bool(clock.matching_status.matching))  # type: ignore[attr-defined]

    watch = bus.z.liveliness().declare_subscriber(liveliness_key(bus.session, "load1"),
                                                  on_token)
    try:
        bus.agent("load", "load1", {"burst": 1, "size": 8})
        deadline = time.monotonic() + 5.0
        while not seen and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        watch.undeclare()
    assert seen == [True]


def test_publisher_killed_while_others_go_on(bus: BusHarness, tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    rec = bus.recorder(out)
    victim = bus.agent("load", "load1", {"burst": 5, "size": 64})
    bus.agent("load", "load2", {"burst": 5, "size": 64})
    bus.tick(30)
    bus.kill9(victim)
    bus.tick(30)
    time.sleep(1.5)  # past the recorder's grace for a vanished liveliness token
    bus.close()
    assert rec.exit_code == 0
    kinds = _kinds(out)
    assert kinds[("load2", "load.sample")] == 5 * 60  # the survivor missed nothing
    assert 0 < kinds[("load1", "load.sample")] <= 5 * 30
    lost = [r.envelope.body for r in iter_recorded(out) if r.envelope.kind == "agent.lost"]
    assert [b.agent_id for b in lost] == ["load1"]  # type: ignore[attr-defined]
    assert kinds[("load2", "agent.bye")] == 1 and kinds[("load1", "agent.bye")] == 0
    assert scan(out).complete


def test_recorder_killed_then_recovered_loses_at_most_a_second(
        bus: BusHarness, tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    rec = bus.recorder(out)
    bus.agent("load", "load1", {"burst": 10, "size": 64})
    received: list[float] = []
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        with lock:
            received.append(time.monotonic())

    sub = bus.z.declare_subscriber(key_expr(bus.session, "load1", LoadSample.STREAM), on)
    bus.tick(300)  # ~3 s of traffic at ~1000 events/s
    killed_at = time.monotonic()
    bus.kill9(rec)
    sub.undeclare()
    assert not scan(out).complete
    fixed = tmp_path / "fixed.mcap"
    res = subprocess.run(cli_command("recover", str(out), "-o", str(fixed)),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "saved" in res.stdout
    saved = sum(1 for r in iter_recorded(fixed) if r.envelope.kind == "load.sample")
    with lock:
        before_last_second = sum(1 for t in received if t <= killed_at - 1.0)
        total = len(received)
    assert total > 2000
    assert before_last_second <= saved <= total
    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None


def test_late_joiner_takes_part(bus: BusHarness, tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    bus.recorder(out)
    bus.agent("asker", "asker", {"period_s": 0.02})
    bus.tick(20)  # requests go unanswered: nobody supervises yet
    bus.agent("echo", "supervisor")
    bus.tick(40)
    bus.close()
    events = [r.envelope for r in iter_recorded(out)]
    requests = [e for e in events if e.kind == "help.request"]
    responses = [e for e in events if e.kind == "help.response"]
    assert len(requests) >= 10 and len(responses) >= 10
    joined = next(i for i, e in enumerate(events) if e.kind == "agent.hello"
                  and e.source == "supervisor")
    asked_after = {e.body.request_id for e in events[joined:]  # type: ignore[attr-defined]
                   if e.kind == "help.request"}
    answered = {e.body.request_id for e in responses}  # type: ignore[attr-defined]
    assert asked_after - answered <= {max(asked_after)}  # all but perhaps the very last


def test_two_sessions_on_one_bus_do_not_see_each_other(bus: BusHarness, tmp_path: Path) -> None:
    other = BusHarness(tmp_path, bus.session + "x", hub=bus.hub)
    try:
        a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
        bus.recorder(a)
        other.recorder(b)
        bus.agent("load", "load1", {"burst": 3})
        other.agent("load", "load1", {"burst": 7})
        bus.tick(10)
        other.tick(10)
        bus.close()
        other.close()
    finally:
        other.close()
    ka, kb = _kinds(a), _kinds(b)
    assert ka[("load1", "load.sample")] == 30 and kb[("load1", "load.sample")] == 70
    assert {r.envelope.session for r in iter_recorded(a)} == {bus.session}
    assert {r.envelope.session for r in iter_recorded(b)} == {other.session}


def test_router_and_client_mode(tmp_path: Path) -> None:
    from coordinator.session.processes import Child, free_port, stop_all

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = Child("router", cli_command("router", "--listen", endpoint), tmp_path / "r.log")
    router.start()
    time.sleep(1.0)
    try:
        h = BusHarness(tmp_path, "routed", hub=endpoint)
        out = tmp_path / "s.mcap"
        h.spawn("recorder", cli_command("record", "--session", "routed", "--out", str(out),
                                        "--mode", "client", "--connect", endpoint))
        h.agent("load", "load1", {"burst": 4}, extra=("--mode", "client"))
        h.tick(10)
        h.close()
    finally:
        stop_all([router])
    assert _kinds(out)[("load1", "load.sample")] == 40


def test_bad_bytes_on_the_bus_become_error_events(bus: BusHarness, tmp_path: Path) -> None:
    out = tmp_path / "s.mcap"
    bus.recorder(out)
    bus.agent("echo", "supervisor")
    seen: list[bytes] = []
    sub = bus.z.declare_subscriber(key_expr(bus.session, "supervisor", "error"),
                                   lambda sample: seen.append(bytes(sample.payload)))
    bus.z.put(key_expr(bus.session, "intruder", "help_request"), b"\xc1not msgpack")
    bus.z.put(key_expr(bus.session, "intruder", "help_request"), json.dumps({"a": 1}).encode())
    deadline = time.monotonic() + 10  # a loaded machine may take a while
    while len(seen) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)  # the recorder got them on the same bus; let it write them
    sub.undeclare()
    bus.close()
    errors = [r.envelope for r in iter_recorded(out) if r.envelope.kind == "error"]
    assert len(errors) == 2 and all(e.source == "supervisor" for e in errors)
    assert all(e.body.stage == "decode" for e in errors)  # type: ignore[attr-defined]
    stats = json.loads(out.with_suffix(".stats.json").read_text())
    assert stats["invalid"] == 2
    assert all(decode_header(r.data) for r in iter_recorded(out))


def _stands_for(reason: str) -> int:
    m = re.search(r"and (\d+) more rejected", reason)
    return 1 + int(m.group(1)) if m else 1


def test_junk_flood_is_bounded_in_memory_and_in_error_events(bus: BusHarness) -> None:
    """50k junk messages, 300 of 2 MiB and 3 over the size limit from a forged source,
    published by a session of their own while the agent is not yet taking anything out
    of its inbox (it waits for a recorder that never comes): before the bounded intake
    the agent held every byte (709 MB measured) and published an error per message."""
    import psutil

    agent = bus.agent("echo", "supervisor")
    assert agent.proc is not None
    proc = psutil.Process(agent.proc.pid)
    errors: list[bytes] = []
    sub = bus.z.declare_subscriber(key_expr(bus.session, "supervisor", "error"),
                                   lambda sample: errors.append(sample.payload.to_bytes()))
    rss_start = peak = proc.memory_info().rss
    watching = threading.Event()

    def watch() -> None:
        nonlocal peak
        while not watching.is_set():
            with contextlib.suppress(psutil.Error):
                peak = max(peak, proc.memory_info().rss)
            time.sleep(0.01)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    forger = open_session(BusConfig(connect=(bus.hub,)))
    try:
        pub = reliable_publisher(forger, key_expr(bus.session, "intruder", "help_request"))
        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:  # type: ignore[attr-defined]
            time.sleep(0.01)
        for i in range(50_000):
            pub.put(b"\xc1junk %d" % i)
        big = b"\xc1" + bytes(2 << 20)
        for _ in range(300):
            pub.put(big)
        huge = b"\xc1" + bytes(DEFAULT_MAX_MESSAGE_BYTES)
        for _ in range(3):
            pub.put(huge)
        time.sleep(1.0)
        pub.undeclare()
    finally:
        forger.close()
    # The agent starts once its wait for the recorder is over (10 s), then takes in
    # what its inbox kept; the session's end flushes what its errors still hold back.
    deadline = time.monotonic() + 30
    while not errors and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.5)
    bus.close()
    watching.set()
    watcher.join(5)
    sub.undeclare()
    bodies = [decode(e).body for e in errors]
    assert all(isinstance(b, Error) and b.stage == "decode" for b in bodies)
    reasons = [b.reason for b in bodies]  # type: ignore[attr-defined]
    assert 2 <= len(bodies) <= 40, len(bodies)  # 50,303 before
    assert sum(map(_stands_for, reasons)) == 50_303  # every rejection is accounted for
    too_large = [r for r in reasons if "exceeds the limit" in r]
    assert too_large and "refused unread" in too_large[0]
    assert {b.error_type for b in bodies} >= {"MalformedMessage", "MessageTooLarge",  # type: ignore[attr-defined]
                                               "InboxFull"}
    grown = (peak - rss_start) >> 20
    assert grown < 200, f"the agent grew by {grown} MiB"
