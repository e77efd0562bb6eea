"""`jisa replay --publish` says where it publishes, and plays a part of a recording:
`--topics` (kinds, sources), `--start` (simulated seconds), `--loop` (until Ctrl-C).
What consumers initialise from (`session.start`, `agent.hello`) is always published."""

from __future__ import annotations

import signal
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from agents.runtime.bus import BusConfig, open_session
from bus_schema import Envelope, decode
from coordinator.cli.app import app
from coordinator.session.processes import cli_command, free_port
from coordinator.session.replay_publish import KEPT_KINDS, PlanError, matches, plan
from recorder.reader import Recorded, read_recording

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
LOAD = GOLDEN / "load-session.mcap"
SESSION = "golden-load-replay"
runner = CliRunner()


@pytest.fixture(scope="module")
def recs() -> list[Recorded]:
    return read_recording(LOAD).events


def test_start_skips_what_came_before_but_keeps_the_session_start(recs: list[Recorded]) -> None:
    steps = plan(recs, start_s=0.5)
    early = [s for s in steps if not s.paced]
    assert early and {s.record.envelope.kind for s in early} <= KEPT_KINDS
    assert steps[:len(early)] == early  # sent first
    assert sum(s.record.envelope.kind == "session.start" for s in steps) == 1
    assert sum(s.record.envelope.kind == "agent.hello" for s in steps) == 4
    paced = [s.record.envelope for s in steps if s.paced]
    assert paced and all(e.stamp_ns >= 0.5e9 for e in paced)
    assert len(paced) == sum(r.envelope.stamp_ns >= 0.5e9 for r in recs)


def test_topics_select_kinds_and_sources(recs: list[Recorded]) -> None:
    kinds = Counter(s.record.envelope.kind for s in plan(recs, topics=["help.*"]))
    assert kinds == {"help.request": 2, "help.response": 2, "agent.hello": 4,
                     "session.start": 1}
    by_source = plan(recs, topics=["load1/*"])
    assert {s.record.envelope.source for s in by_source
            if s.record.envelope.kind not in KEPT_KINDS} == {"load1"}
    assert len(by_source) == 402 + 4 + 1 - 1  # load1's events, every hello, the start
    assert matches(recs[0], [recs[0].topic])  # a key expression matches itself


def test_replace_drops_the_agent_and_the_recorder_is_never_published(recs: list[Recorded]) -> None:
    sources = {s.record.envelope.source for s in plan(recs, replace="supervisor")}
    assert "supervisor" not in sources and "recorder" not in sources


def test_a_plan_with_nothing_to_publish_is_refused(recs: list[Recorded]) -> None:
    with pytest.raises(PlanError, match="matches no event"):
        plan(recs, topics=["slam.*"])
    with pytest.raises(PlanError, match="leaves nothing to publish"):
        plan(recs, start_s=100.0)


@pytest.mark.parametrize(("args", "message"), [
    (["--start", "-1"], "--start must be >= 0"),
    (["--start", "nan"], "--start must be >= 0"),
    (["--start", "100"], "--start 100 leaves nothing to publish"),
    (["--topics", "help.*,"], "no empty globs"),
    (["--topics", "slam.*"], "--topics slam.* matches no event"),
    (["--rate", "nan"], "--rate must be >= 0"),
    (["--loop", "--replace", "supervisor"], "--loop cannot be used with --replace"),
    (["--json", "out.json"], "--json applies to --verify"),
])
def test_bad_publish_options_are_refused_with_one_line(args: list[str], message: str) -> None:
    res = runner.invoke(app, ["replay", str(LOAD), "--publish", *args])
    assert res.exit_code == 2 and message in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr


@pytest.mark.parametrize("option", [["--loop"], ["--start", "1"], ["--topics", "clock"]])
def test_publish_options_are_refused_with_verify(option: list[str]) -> None:
    res = runner.invoke(app, ["replay", str(LOAD), "--verify", *option])
    assert res.exit_code == 2 and "applies to --publish" in res.stderr, res.stderr


class _Listener:
    """A bus the replay connects to, counting what arrives on the replay's session."""

    def __init__(self) -> None:
        self.hub = f"tcp/127.0.0.1:{free_port()}"
        self.z = open_session(BusConfig(listen=(self.hub,)))
        self.got: list[Envelope] = []
        self._lock = threading.Lock()
        self.sub = self.z.declare_subscriber(f"jisa/{SESSION}/**", self._on)

    def _on(self, sample: object) -> None:
        env = decode(bytes(sample.payload.to_bytes()))  # type: ignore[attr-defined]
        with self._lock:
            self.got.append(env)

    def count(self) -> int:
        with self._lock:
            return len(self.got)

    def settle(self, timeout_s: float = 5.0) -> None:
        """Until nothing more arrives for half a second."""
        deadline = time.monotonic() + timeout_s
        last = -1
        while time.monotonic() < deadline and self.count() != last:
            last = self.count()
            time.sleep(0.5)


@pytest.fixture()
def listener() -> Iterator[_Listener]:
    bus = _Listener()
    yield bus
    bus.sub.undeclare()
    bus.z.close()


@pytest.mark.integration
def test_publish_says_where_and_how_to_watch_and_sends_everything(listener: _Listener) -> None:
    res = subprocess.run(cli_command("replay", str(LOAD), "--publish", "--rate", "0",
                                     "--connect", listener.hub),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    first, watch = res.stdout.splitlines()[:2]
    assert first.startswith("publishing 834 of 834 events of session golden-load as "
                            f"{SESSION} on {listener.hub}")
    assert f"jisa view --live {SESSION} --connect {listener.hub}" in watch
    assert f"jisa record --session {SESSION} --connect {listener.hub}" in watch
    listener.settle()
    assert listener.count() == 834


@pytest.mark.integration
def test_publish_from_a_start_time_with_a_topic_filter(listener: _Listener) -> None:
    res = subprocess.run(cli_command("replay", str(LOAD), "--publish", "--rate", "0",
                                     "--start", "0.5", "--topics", "help.*,asker/*",
                                     "--connect", listener.hub),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "--topics help.*,asker/*; from simulated 0.5 s" in res.stdout
    listener.settle()
    expected = Counter(s.record.envelope.kind for s in plan(
        read_recording(LOAD).events, topics=["help.*", "asker/*"], start_s=0.5))
    got = Counter(e.kind for e in listener.got)
    assert got == expected
    assert got["session.start"] == 1 and got["agent.hello"] == 4
    assert got["help.request"] == 1 and "load.sample" not in got and "clock" not in got
    assert all(e.stamp_ns >= 0.5e9 for e in listener.got if e.kind not in KEPT_KINDS)


@pytest.mark.integration
def test_publish_loop_plays_again_until_interrupted(listener: _Listener) -> None:
    one_pass = len(plan(read_recording(LOAD).events, topics=["clock"]))
    proc = subprocess.Popen(cli_command("replay", str(LOAD), "--publish", "--rate", "0",
                                        "--loop", "--topics", "clock", "--connect",
                                        listener.hub),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while listener.count() < 3 * one_pass and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out + err
    assert "--loop: until Ctrl-C" in out and "stopped (Ctrl-C)" in out
    listener.settle()
    kinds = Counter(e.kind for e in listener.got)
    assert kinds["session.start"] >= 3  # every pass starts the session again
    assert kinds["clock"] >= 3 * 20
    assert set(kinds) == {"clock", "session.start", "agent.hello"}
