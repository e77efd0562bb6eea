"""Validation of the ids that become key-expression segments."""

from __future__ import annotations

from bus_schema import check_name

RESERVED_IDS = frozenset({"launcher", "recorder", "*", "**"})


def validate_session_id(value: str) -> str:
    return check_name("session id", value)


def validate_agent_id(value: str) -> str:
    check_name("agent id", value)
    if value in RESERVED_IDS:
        raise ValueError(f"agent id {value!r} is reserved")
    return value
