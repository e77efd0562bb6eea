"""The messages a console page sends over its websocket, and their validation.

Every message is one JSON object with an `op`:

- `{"op": "respond", "request_id": ID, "decision": "approve"|"decline"}`
- `{"op": "respond", "request_id": ID, "decision": "edit", "edit": {"y": Y, "x": X, "turns": T}}`
- `{"op": "delete", "target": AGENT, "cluster": C, "pieces": [P, ...]}`

Anything else raises `ProtocolError` with a reason the page shows as it is.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Literal, cast

MAX_MESSAGE_BYTES = 64 << 10
DECISIONS = ("approve", "decline", "edit")


class ProtocolError(ValueError):
    """A message from the page that is not one of the known actions."""


@dataclass(frozen=True)
class Respond:
    request_id: str
    decision: Literal["approve", "decline", "edit"]
    edit: dict[str, int] | None = None


@dataclass(frozen=True)
class Delete:
    target: str
    cluster: int
    pieces: tuple[int, ...]


UiAction = Respond | Delete


def _int(obj: dict[str, Any], key: str, what: str) -> int:
    v = obj.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProtocolError(f"{what}: {key!r} must be an integer, not {v!r}")
    return v


def _str(obj: dict[str, Any], key: str, what: str) -> str:
    v = obj.get(key)
    if not isinstance(v, str) or not v or len(v) > 200:
        raise ProtocolError(f"{what}: {key!r} must be a non-empty string")
    return v


def parse_message(text: str | bytes) -> UiAction:
    if len(text) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(text)} bytes (at most {MAX_MESSAGE_BYTES})")
    try:
        msg = json.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"not JSON: {exc}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("a message must be a JSON object")
    op = msg.get("op")
    if op == "respond":
        rid = _str(msg, "request_id", "respond")
        decision = msg.get("decision")
        if decision not in DECISIONS:
            raise ProtocolError(f"respond: decision must be one of {', '.join(DECISIONS)}, "
                                f"not {decision!r}")
        if decision != "edit":
            if msg.get("edit") not in (None, {}):
                raise ProtocolError(f"respond: only an edit carries 'edit', not {decision}")
            return Respond(rid, cast(Literal["approve", "decline"], decision))
        edit = msg.get("edit")
        if not isinstance(edit, dict) or set(edit) != {"y", "x", "turns"}:
            raise ProtocolError("respond: an edit needs 'edit': {y, x, turns}")
        y, x, turns = (_int(edit, k, "edit") for k in ("y", "x", "turns"))
        if not 0 <= turns <= 3:
            raise ProtocolError(f"edit: turns must be 0..3, not {turns}")
        return Respond(rid, "edit", {"y": y, "x": x, "turns": turns})
    if op == "delete":
        target = _str(msg, "target", "delete")
        cluster = _int(msg, "cluster", "delete")
        pieces = msg.get("pieces")
        if not isinstance(pieces, list) or not pieces or len(pieces) > 10_000 or any(
                isinstance(p, bool) or not isinstance(p, int) for p in pieces):
            raise ProtocolError("delete: 'pieces' must be a non-empty list of integers")
        return Delete(target, cluster, tuple(sorted(set(pieces))))
    raise ProtocolError(f"unknown op {op!r} (known: respond, delete)")
