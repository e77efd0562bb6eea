"""The console's web server without a bus: the token rule and the websocket's answers to
bad input (the browser end to end is in test_console_e2e.py)."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import aiohttp

from agents.runtime.shell import ShellConfig
from agents.supervisor.console.reducer import ConsoleSupervisor
from agents.supervisor.console.server import ConsoleShell


def _shell(**config: Any) -> ConsoleShell:
    return ConsoleShell(ConsoleSupervisor(), ShellConfig("s", "supervisor", 0, config=config))


async def _get(url: str) -> int:
    async with aiohttp.ClientSession() as s, s.get(url) as r:
        return r.status


async def _ws_exchange(url: str, messages: list[str | bytes], last: str
                       ) -> list[dict[str, Any]]:
    out = []
    async with aiohttp.ClientSession() as s, s.ws_connect(url) as ws:
        for m in messages:
            await (ws.send_bytes(m) if isinstance(m, bytes) else ws.send_str(m))
            out.append(json.loads((await ws.receive(timeout=5)).data))
        await ws.send_str(last)  # valid: goes to the shell thread, no answer from here
        await asyncio.sleep(0.2)
    return out


def test_loopback_needs_no_token_and_bad_messages_get_a_reason() -> None:
    shell = _shell()
    shell.web.start()
    try:
        url = shell.web.url
        assert url.startswith("http://127.0.0.1:") and "token" not in url
        assert asyncio.run(_get(url)) == 200
        replies = asyncio.run(_ws_exchange(url.replace("http", "ws") + "ws", [
            "{oops", b"\x00"], '{"op": "respond", "request_id": "r", "decision": "approve"}'))
        assert [r["ok"] for r in replies] == [False, False]
        assert "not JSON" in replies[0]["message"]
        assert "binary" in replies[1]["message"]
        # a valid message reaches the shell thread, which is not running here
        assert not shell._inbox.empty()
    finally:
        shell.web.stop()


def test_another_address_requires_the_token() -> None:
    shell = _shell(host="0.0.0.0")
    shell.web.start()
    try:
        url = shell.web.url
        assert "?token=" in url and len(url.split("token=")[1]) >= 16
        local = url.replace("0.0.0.0", "127.0.0.1")
        assert asyncio.run(_get(local)) == 200
        assert asyncio.run(_get(local.split("?")[0])) == 403
        assert asyncio.run(_get(local.split("?")[0] + "?token=wrong")) == 403
        assert asyncio.run(_get(local.split("?")[0] + "ws")) == 403
    finally:
        shell.web.stop()
