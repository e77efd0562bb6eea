"""Opening a Zenoh session from our bus configuration: the only place that builds a
`zenoh.Config`.

Defaults: peer mode on loopback, multicast scouting off (it is unavailable in many
sandboxes and CI machines, and explicit endpoints make sessions reproducible). A
process listens on its own port (0 = let the OS choose) and connects to the session's
hub endpoint; gossip scouting then links the peers to each other. `mode="client"`
reaches a router (`jisa router`) instead.

Two files can add to the settings: a user's Zenoh configuration (`config_file`, JSON5:
`--zenoh-config FILE` or `ZENOH_CONFIG`), the base the settings above are written onto,
and the launcher's JSON overlays (`overlays`: the credentials of one process, or the
hub's authentication and access control rules), merged last, value by value. A child
of `jisa launch` finds its overlay through the `JISA_BUS_CREDENTIALS` environment
variable (a file path: the password itself is never in an argument list).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

from agents.runtime.logs import init_zenoh_log

log = logging.getLogger(__name__)
CREDENTIALS_ENV = "JISA_BUS_CREDENTIALS"
"""The environment variable through which the launcher hands a child the path of its
credentials overlay."""


@dataclass(frozen=True)
class BusConfig:
    mode: Literal["peer", "client", "router"] = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    config_file: str | None = None
    """A user's Zenoh configuration file (JSON5): what the settings above do not say
    (TLS, authentication, access control, ...) comes from it."""
    overlays: tuple[str, ...] = ()
    """JSON files written by the launcher, merged onto the configuration last."""

    def to_json(self) -> dict[str, Any]:
        return {"mode": self.mode, "listen": list(self.listen), "connect": list(self.connect),
                "multicast_scouting": self.multicast_scouting,
                "config_file": self.config_file, "overlays": list(self.overlays)}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> BusConfig:
        return cls(
            mode=data.get("mode", "peer"),
            listen=tuple(data.get("listen", ("tcp/127.0.0.1:0",))),
            connect=tuple(data.get("connect", ())),
            multicast_scouting=bool(data.get("multicast_scouting", False)),
            config_file=data.get("config_file"),
            overlays=tuple(data.get("overlays", ())),
        )


def merge_json(conf: zenoh.Config, value: Any, path: str = "") -> None:
    """Write `value` onto `conf` leaf by leaf: an object is descended into (so an overlay
    adds to a section instead of replacing it), anything else is inserted whole."""
    if isinstance(value, dict) and (value or not path):
        for key, item in value.items():
            merge_json(conf, item, f"{path}/{key}" if path else str(key))
    else:
        conf.insert_json5(path, json.dumps(value))


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    conf = zenoh.Config.from_file(cfg.config_file) if cfg.config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    if cfg.mode == "client":
        # A client only connects; it does not listen.
        conf.insert_json5("listen/endpoints", "[]")
    else:
        conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    if cfg.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    for overlay in cfg.overlays:
        merge_json(conf, json.loads(Path(overlay).read_text()))
    return conf


def open_session(cfg: BusConfig) -> zenoh.Session:
    """Every process opens the bus here, so zenoh's own log starts here (`RUST_LOG`)."""
    init_zenoh_log()
    conf = zenoh_config(cfg)
    log.debug("opening a zenoh session: mode %s, listen %s, connect %s", cfg.mode,
              ", ".join(cfg.listen) or "-", ", ".join(cfg.connect) or "-")
    return zenoh.open(conf)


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


def wait_matched(pub: zenoh.Publisher, timeout_s: float) -> bool:
    """Whether a subscriber matches `pub` within `timeout_s`: a put on a publisher that
    has just been declared reaches no one the session does not know of yet."""
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        # (the stubs type matching_status as bool; it is a MatchingStatus)
        if pub.matching_status.matching:  # type: ignore[attr-defined]
            return True
        time.sleep(0.005)
    return False


def wait_for_recorder(z: zenoh.Session, session: str, timeout_s: float) -> bool:
    pub = z.declare_publisher(recorder_presence_key(session))
    try:
        return wait_matched(pub, timeout_s)
    finally:
        pub.undeclare()


_PUBLISH = ["put", "delete", "liveliness_token"]
_OBSERVE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]


def session_access_control(session: str, processes: dict[str, bool]) -> dict[str, Any]:
    """Zenoh `access_control` rules for the router of one session, whose users are the
    session's processes (`processes`: user -> whether it may answer requests).

    Every user may subscribe to the session (`jisa/<session>/**`, `jisa-ctl/<session>/**`)
    and is delivered what is published there; it may publish (and hold a liveliness
    token) only under its own source id; only a responder (a supervisor, a coordinator)
    may publish help responses, time-outs and interventions, and nobody but the router's
    own session (the launcher) the clock and session.start/end. Everything else is
    refused (default deny). Rules hold on the router: a message it drops at ingress
    reaches nobody, as long as every process is a client of that router."""
    from bus_schema.events import (
        Clock,
        HelpResponse,
        HelpTimeout,
        Intervention,
        SessionEnd,
        SessionStart,
    )

    scope = [f"jisa/{session}/**", f"jisa-ctl/{session}/**"]
    users = sorted(processes)
    rules: list[dict[str, Any]] = [
        {"id": "observe", "messages": _OBSERVE, "flows": ["ingress", "egress"],
         "permission": "allow", "key_exprs": scope},
        {"id": "deliver", "messages": _PUBLISH, "flows": ["egress"], "permission": "allow",
         "key_exprs": scope},
        {"id": "launcher-only", "messages": ["put", "delete"], "flows": ["ingress"],
         "permission": "deny", "key_exprs": [f"jisa/{session}/*/{s.STREAM}"
                                              for s in (Clock, SessionStart, SessionEnd)]},
        {"id": "responders-only", "messages": ["put", "delete"], "flows": ["ingress"],
         "permission": "deny", "key_exprs": [f"jisa/{session}/*/{s.STREAM}"
                                              for s in (HelpResponse, HelpTimeout, Intervention)]},
    ]
    subjects: list[dict[str, Any]] = [{"id": "everyone", "usernames": users}]
    policies: list[dict[str, Any]] = [
        {"id": "everyone", "rules": ["observe", "deliver", "launcher-only"],
         "subjects": ["everyone"]}]
    for i, user in enumerate(users):
        rules.append({"id": f"own-{i}", "messages": _PUBLISH, "flows": ["ingress"],
                      "permission": "allow",
                      "key_exprs": [f"jisa/{session}/{user}/**", f"jisa-ctl/{session}/{user}/**"]})
        subjects.append({"id": f"user-{i}", "usernames": [user]})
        policies.append({"id": f"own-{i}", "rules": [f"own-{i}"], "subjects": [f"user-{i}"]})
    others = [u for u in users if not processes[u]]
    if others:  # a subject without usernames would match every link
        subjects.append({"id": "non-responders", "usernames": others})
        policies.append({"id": "non-responders", "rules": ["responders-only"],
                         "subjects": ["non-responders"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}
