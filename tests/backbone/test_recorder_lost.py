"""The recorder's `agent.lost` rule at a stop: an agent's bye may arrive after its
liveliness token's deletion (they travel separately), and an agent that stopped
cleanly just before the recorder did is not lost."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from agents.runtime.bus import BusConfig, liveliness_key
from bus_schema import Envelope, encode
from bus_schema.events import AgentBye, AgentHello
from recorder.mcap_store import McapStore
from recorder.node import LOST_GRACE_S, Recorder
from recorder.reader import iter_recorded


def _item(env: Envelope) -> tuple[str, bytes, int]:
    return (env.key, encode(env), time.time_ns())


def _stopped_recorder(tmp_path: Path, bye_after_s: float | None) -> list[str]:
    """Kinds recorded when ``a``'s token vanishes and the recorder is stopping; its
    bye arrives ``bye_after_s`` later (None: never)."""
    out = tmp_path / "s.mcap"
    rec = Recorder("s1", out, BusConfig())
    with open(out, "wb") as f:
        rec._store = store = McapStore(f)
        rec._handle(_item(Envelope("s1", "a", 0, 0, AgentHello("a", "load", {}, 0, "v"))))
        rec._handle((liveliness_key("s1", "a"), "alive"))
        rec._handle((liveliness_key("s1", "a"), "gone"))
        late = None
        if bye_after_s is not None:
            bye = Envelope("s1", "a", 1, 1, AgentBye("stopped", "d", 0, 1))
            late = threading.Timer(bye_after_s, rec._inbox.put, args=(_item(bye),))
            late.start()
        started = time.monotonic()
        rec._await_byes()
        waited = time.monotonic() - started
        rec._drain(quiet_s=0.0)
        rec._check_lost(float("inf"))
        store.finish()
        if late is not None:
            late.join()
    assert waited <= LOST_GRACE_S + 0.2
    return [r.envelope.kind for r in iter_recorded(out)]


def test_a_bye_that_arrives_after_the_token_vanished_is_waited_for(tmp_path: Path) -> None:
    assert _stopped_recorder(tmp_path, 0.4) == ["agent.hello", "agent.bye"]


def test_an_agent_gone_without_a_bye_is_lost_after_the_grace(tmp_path: Path) -> None:
    assert _stopped_recorder(tmp_path, None) == ["agent.hello", "agent.lost"]
