"""A session's bus as the launcher sees it: who is on it (liveliness queries), and the
files a secure session's bus runs on (`jisa launch --secure`): one user and random
password per process, the router's password file and its access control rules
(`agents.runtime.bus.session_access_control`), each written so that only its owner can
read it, in a private temporary directory the launcher removes at the end."""

from __future__ import annotations

import json
import os
import secrets
import tempfile
import time
from pathlib import Path

import zenoh

from agents.runtime.bus import liveliness_key, session_access_control
from bus_schema import session_selector
from coordinator.session.plan import Scenario

RESPONDER_KINDS = frozenset({"coordinator", "slam-coordinator", "echo", "sim-supervisor",
                             "slam-supervisor", "console", "scripted"})
"""Agent kinds that answer requests or intervene: on a secure bus, only they may publish
help responses, time-outs and interventions (besides the ids a coordinator's config
names as its `supervisors`)."""




def responders(scenario: Scenario) -> set[str]:
    """The agents that may answer and intervene on a secure bus."""
    named = {str(s) for a in scenario.agents for s in (a.config.get("supervisors") or ())}
    return {a.agent_id for a in scenario.agents
            if a.kind in RESPONDER_KINDS or a.agent_id in named}


def write_bus_files(session: str, scenario: Scenario, processes: list[str]
                    ) -> tuple[Path, dict[str, Path]]:
    """(the private directory, {"hub": the router's overlay, process: its credentials})."""
    where = Path(tempfile.mkdtemp(prefix="jisa-bus-"))  # mode 0700
    passwords = {name: secrets.token_urlsafe(24) for name in processes}
    users = where / "users.txt"
    private_file(users, "".join(f"{u}:{p}\n" for u, p in passwords.items()))
    allowed = responders(scenario)
    acl = session_access_control(session, {n: n in allowed for n in processes})
    files = {"hub": where / "hub.json"}
    private_file(files["hub"], json.dumps({
        "transport": {"auth": {"usrpwd": {"dictionary_file": str(users)}}},
        "access_control": acl}, indent=1))
    for name, password in passwords.items():
        files[name] = where / f"{name}.json"
        private_file(files[name], json.dumps(
            {"transport": {"auth": {"usrpwd": {"user": name, "password": password}}}}))
    return where, files


def private_file(path: Path, text: str) -> None:
    """Write a file only its owner can read (it holds passwords)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def running_agents(z: zenoh.Session, session: str, timeout_s: float = 1.0) -> list[str]:
    """The agents whose liveliness tokens the bus already carries for `session`."""
    names = set()
    for reply in z.liveliness().get(session_selector(session), timeout=timeout_s):
        if reply.ok is not None:
            parts = str(reply.ok.key_expr).split("/")
            if len(parts) >= 3:
                names.add(parts[2])
    return sorted(names)


def wait_token(z: zenoh.Session, session: str, agent: str, timeout_s: float) -> bool:
    """True once `agent`'s liveliness token is visible (used by the bench and tests)."""
    deadline = time.monotonic() + timeout_s
    key = liveliness_key(session, agent)
    while time.monotonic() < deadline:
        replies = list(z.liveliness().get(key, timeout=0.5))
        if any(r.ok is not None for r in replies):
            return True
        time.sleep(0.05)
    return False
