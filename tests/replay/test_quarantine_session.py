"""A message with a valid envelope and a malformed body, sent into a real recorded
session, ends in the recording's quarantine channel: every reader still reads the rest,
and the session's summary says it is not ok."""

from __future__ import annotations

import dataclasses
import json
import subprocess
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console

from agents.runtime.bus import BusConfig, open_session
from bus_schema import Envelope, encode, key_expr
from bus_schema.codec import packb, unpackb
from bus_schema.events import HelpRequest
from coordinator.session.launcher import Launcher
from coordinator.session.processes import cli_command, free_port
from coordinator.session.scenarios import get_scenario
from recorder.reader import read_recording
from recorder.replay import verify

pytestmark = pytest.mark.integration


def _bad_request(session: str) -> bytes:
    env = Envelope(session, "intruder", 0, 0,
                   HelpRequest("r9", "intruder", "t", "m", 0.5, 1.0, "wait", 0, True))
    raw = unpackb(encode(env))
    raw["body"]["sc_value"] = "very"  # a valid envelope, a body that does not decode
    return packb(raw)


def test_a_bad_body_in_a_session_is_quarantined(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(BusConfig(mode="router", listen=(endpoint,)))
    other = open_session(BusConfig(mode="client", connect=(endpoint,)))
    session = "quarantine-test"

    class Intruded(Launcher):
        sent = False

        def _table(self, sim_s: float, *rest: Any) -> Any:
            if sim_s >= 0.5 and not self.sent:
                self.sent = True
                other.put(key_expr(session, "intruder", "help_request"), _bad_request(session))
            return super()._table(sim_s, *rest)

    sc = get_scenario("load")
    sc = dataclasses.replace(sc, sim_seconds=2.0)
    try:
        launcher = Intruded(sc, 1, tmp_path, session, router=endpoint,
                            console=Console(quiet=True))
        result = launcher.run()
    finally:
        other.close()
        router.close()
    assert launcher.sent
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["ok"] is False and not result.ok
    assert "1 invalid event(s) quarantined" in summary["reason"]
    assert summary["recorder"]["quarantined"] == 1
    assert summary["recorder"]["invalid_body"] == 1
    mcap = tmp_path / "session.mcap"
    rec = read_recording(mcap)
    assert rec.damage.quarantined == 1 and not rec.damage.damaged
    assert "body of help.request from intruder" in rec.damage.quarantine_reasons[0]
    assert "intruder" not in {e.source for e in rec.envelopes}
    assert sum(1 for e in rec.envelopes if e.kind == "load.sample") == 2 * 20 * 40
    assert verify(mcap).ok
    for args in (["replay", str(mcap), "--verify"], ["inspect", str(mcap)],
                 ["view", str(mcap), "-o", str(tmp_path / "s.rrd")]):
        res = subprocess.run(cli_command(*args), capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, (args, res.stdout, res.stderr)
        assert "1 quarantined message(s) skipped" in res.stderr
