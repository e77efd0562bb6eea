"""Real processes on a real Zenoh bus for integration tests: the test process is the
hub and the session clock; agents and the recorder are `jisa` child processes that
connect to it over tcp/127.0.0.1 with multicast scouting off."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any

from agents.runtime.bus import BusConfig, open_session
from agents.runtime.ports import OutputPort
from bus_schema.events import Clock, SessionEnd
from coordinator.session.bus_access import wait_token
from coordinator.session.processes import Child, cli_command, free_port, stop_all


class BusHarness:
    def __init__(self, tmp: Path, session: str, hub: str | None = None) -> None:
        self.tmp = tmp
        self.session = session
        self.own_hub = hub is None
        self.hub = hub or f"tcp/127.0.0.1:{free_port()}"
        cfg = BusConfig(listen=(self.hub,)) if self.own_hub else BusConfig(connect=(self.hub,))
        self.z = open_session(cfg)
        self.clock = OutputPort(self.z, session, "launcher")
        self.children: list[Child] = []
        self.now_ns = 0
        self.closed = False

    def spawn(self, name: str, argv: list[str], wait: bool = True) -> Child:
        child = Child(name, argv, self.tmp / "logs" / f"{self.session}-{name}.log")
        child.start()
        self.children.append(child)
        if wait and not wait_token(self.z, self.session, name, 30.0):
            raise AssertionError(f"{name} did not come alive:\n{child.log_tail()}")
        return child

    def recorder(self, out: Path, name: str = "recorder") -> Child:
        return self.spawn(name, cli_command(
            "record", "--session", self.session, "--out", str(out), "--stats",
            str(out.with_suffix(".stats.json")), "--connect", self.hub))

    def agent(self, kind: str, agent_id: str, config: dict[str, Any] | None = None,
              extra: tuple[str, ...] = ()) -> Child:
        return self.spawn(agent_id, cli_command(
            "agent", kind, "--id", agent_id, "--session", self.session, "--config",
            json.dumps(config or {}), "--connect", self.hub, *extra))

    def tick(self, n: int, step_ms: float = 10.0, wall_s: float = 0.01) -> None:
        for _ in range(n):
            self.now_ns += int(step_ms * 1e6)
            self.clock.emit(Clock(), self.now_ns)
            time.sleep(wall_s)

    def kill9(self, child: Child) -> None:
        assert child.proc is not None
        child.proc.send_signal(signal.SIGKILL)
        child.proc.wait(10)
        child.poll()

    def stop(self, *children: Child, timeout_s: float = 20.0) -> None:
        stop_all(list(children), timeout_s)

    def close(self) -> None:
        """End the session as the launcher does: `session.end` from the clock, a wait for
        the agents to stop by themselves, signals only for stragglers, the recorder last.
        (Signals first left an agent running now and then: in one run of
        test_publisher_killed_while_others_go_on the survivor ignored three SIGTERMs, was
        killed after 20 s and recorded as lost: docs/architecture.md.)"""
        if self.closed:  # the test's own close, then the fixture's
            return
        self.closed = True
        agents = [c for c in self.children if "recorder" not in c.name]
        self.clock.emit(SessionEnd(reason="harness closed", ok=True), self.now_ns)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(c.poll() is None for c in agents):
            time.sleep(0.02)
        stop_all(agents)
        stop_all(self.children, timeout_s=30.0)
        self.clock.close()
        self.z.close()
