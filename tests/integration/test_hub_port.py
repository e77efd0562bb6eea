"""A session's hub port (coordinator/session/processes.py, `open_hub`): the port the OS
offered may be taken before the hub binds it, by another session starting on the same
machine (a sweep's cells on one worker node); the hub then chooses another."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest
import zenoh

from agents.runtime.bus import BusConfig
from coordinator.session import processes

pytestmark = pytest.mark.integration

@pytest.fixture
def taken_port() -> Iterator[int]:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield int(s.getsockname()[1])


def test_a_hub_whose_port_was_taken_listens_on_another(
        taken_port: int, monkeypatch: pytest.MonkeyPatch) -> None:
    offered = [taken_port]  # the first offer is the taken port, then the OS's own
    real = processes.free_port
    monkeypatch.setattr(processes, "free_port", lambda: offered.pop() if offered else real())
    hub, z = processes.open_hub(lambda hub: BusConfig(listen=(hub,)))
    try:
        assert hub.startswith("tcp/127.0.0.1:")
        assert hub != f"tcp/127.0.0.1:{taken_port}"
        with socket.create_connection(("127.0.0.1", int(hub.rsplit(":", 1)[1])), 5.0):
            pass  # the hub listens where it says
    finally:
        z.close()


def test_a_hub_gives_up_after_its_attempts_and_on_other_errors(
        taken_port: int, monkeypatch: pytest.MonkeyPatch) -> None:
    offers: list[int] = []

    def always_taken() -> int:
        offers.append(taken_port)
        return taken_port

    monkeypatch.setattr(processes, "free_port", always_taken)
    with pytest.raises(zenoh.ZError, match="Address already in use"):
        processes.open_hub(lambda hub: BusConfig(listen=(hub,)))
    assert len(offers) == processes.PORT_ATTEMPTS
    offers.clear()
    # Not a taken port (here: no such protocol): raised at the first attempt.
    with pytest.raises(zenoh.ZError):
        processes.open_hub(lambda hub: BusConfig(listen=(hub.replace("tcp/", "nope/"),)))
    assert len(offers) == 1
