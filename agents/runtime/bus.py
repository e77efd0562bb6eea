"""Opening a Zenoh session from our bus configuration: the only place that builds a
`zenoh.Config`.

Defaults: peer mode on loopback, multicast scouting off (it is unavailable in many
sandboxes and CI machines, and explicit endpoints make sessions reproducible). A
process listens on its own port (0 = let the OS choose) and connects to the session's
hub endpoint; gossip scouting then links the peers to each other. `mode="client"`
reaches a router (`jisa router`) instead.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Literal

import zenoh


@dataclass(frozen=True)
class BusConfig:
    mode: Literal["peer", "client", "router"] = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False

    def to_json(self) -> dict[str, Any]:
        return {"mode": self.mode, "listen": list(self.listen), "connect": list(self.connect),
                "multicast_scouting": self.multicast_scouting}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> BusConfig:
        return cls(
            mode=data.get("mode", "peer"),
            listen=tuple(data.get("listen", ("tcp/127.0.0.1:0",))),
            connect=tuple(data.get("connect", ())),
            multicast_scouting=bool(data.get("multicast_scouting", False)),
        )


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    if cfg.mode == "client":
        # A client only connects; it does not listen.
        conf.insert_json5("listen/endpoints", "[]")
    else:
        conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    if cfg.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    return conf


def open_session(cfg: BusConfig) -> zenoh.Session:
    return zenoh.open(zenoh_config(cfg))


def liveliness_key(session: str, agent_id: str) -> str:
    return f"jisa/{session}/{agent_id}/alive"


def reliable_publisher(z: zenoh.Session, key: str) -> zenoh.Publisher:
    """Reliable delivery with congestion control BLOCK: DROP loses messages in bursts."""
    return z.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )


def recorder_presence_key(session: str) -> str:
    """A key only the recorder subscribes to. Its subscriptions reach a peer in the order
    they were declared, so once this one matches, the peer also knows the recorder's
    `jisa/<session>/**` subscription and its first events will be recorded."""
    return f"jisa-ctl/{session}/recorder/present"


def wait_for_recorder(z: zenoh.Session, session: str, timeout_s: float) -> bool:
    import time

    pub = z.declare_publisher(recorder_presence_key(session))
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            # (the stubs type matching_status as bool; it is a MatchingStatus)
            if pub.matching_status.matching:  # type: ignore[attr-defined]
                return True
            time.sleep(0.005)
        return False
    finally:
        pub.undeclare()
