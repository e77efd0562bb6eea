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
        # the one valid message is queued for the shell thread, which is not running
        # here (the web side also queues ticks, so look at the action queue itself)
        assert shell._actions.qsize() == 1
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


async def _binary(ws: aiohttp.ClientWebSocketResponse) -> bytes:
    msg = await ws.receive(timeout=5)
    assert msg.type == aiohttp.WSMsgType.BINARY, msg
    return bytes(msg.data)


def test_the_map_goes_out_as_a_keyframe_per_tab_then_deltas() -> None:
    import struct

    import numpy as np

    from bus_schema import Envelope
    from bus_schema.slam import SlamMapDelta

    shell = _shell()
    r = shell.console
    shell.state = r.init("supervisor", {}, 0)

    def feed(keyframe: bool, index: list[int], values: list[int]) -> None:
        d = SlamMapDelta("global", 0, keyframe, 0.0, 0.0, 0.1, 4, 5,
                         np.asarray(index, dtype=np.int64), np.asarray(values, dtype=np.int8))
        shell.state, _ = r.step(shell.state, Envelope("s", "coordinator", 1, 1, d))

    async def wait_for_client(n: int) -> None:
        for _ in range(200):
            if shell._want_keyframe.qsize() >= n:
                return
            await asyncio.sleep(0.01)
        raise AssertionError("the tab did not connect")

    async def run(url: str) -> None:
        async with aiohttp.ClientSession() as s:
            a = await s.ws_connect(url)
            await wait_for_client(1)
            shell.push_map()  # no map yet: the tab waits for its keyframe
            feed(True, [], [-1] * 20)
            shell.push_map()
            key = await _binary(a)
            assert struct.unpack_from("<B3xIIiI", key) == (1, 4, 5, 0, 20)
            feed(False, [7, 13], [100, 0])
            shell.push_map()
            d = await _binary(a)
            assert struct.unpack_from("<B3xIIiI", d)[0::4] == (2, 2)
            assert np.frombuffer(d, "<i4", 2, 20).tolist() == [7, 13]
            assert np.frombuffer(d, np.int8, 2, 28).tolist() == [100, 0]
            b = await s.ws_connect(url)
            await wait_for_client(1)
            shell.push_map()  # nothing changed: only the new tab gets the keyframe
            key_b = await _binary(b)
            assert np.frombuffer(key_b, np.int8, 20, 20)[[7, 13]].tolist() == [100, 0]
            try:  # and the first tab nothing
                extra = await a.receive(timeout=0.3)
                assert extra.type != aiohttp.WSMsgType.BINARY, extra
            except TimeoutError:
                pass
            await a.close()
            await b.close()

    shell.web.start()
    try:
        asyncio.run(run(shell.web.url.replace("http", "ws") + "ws"))
    finally:
        shell.web.stop()
