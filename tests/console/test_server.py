"""The console's web server without a bus: the token, `Host` and `Origin` rules, the
websocket's answers to bad input and the map pushes (HTTPS: test_tls.py; the browser end
to end: test_console_e2e.py)."""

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


def _base(url: str) -> str:
    """The console's URL without its token."""
    return url.split("?")[0]


def _ws_url(url: str, token: str | None) -> str:
    """The websocket's URL for a console's URL (with `token`, if any)."""
    ws = _base(url).replace("http", "ws", 1) + "ws"
    return ws + (f"?token={token}" if token is not None else "")


async def _get(url: str, **headers: str) -> int:
    async with aiohttp.ClientSession() as s, s.get(url, headers=headers) as r:
        return r.status


async def _refusal(url: str, **headers: str) -> tuple[int, str]:
    async with aiohttp.ClientSession() as s, s.get(url, headers=headers) as r:
        return r.status, await r.text()


async def _ws_exchange(url: str, messages: list[str | bytes], last: str,
                       origin: str | None = None) -> list[dict[str, Any]]:
    out = []
    async with aiohttp.ClientSession() as s, s.ws_connect(url, origin=origin) as ws:
        for m in messages:
            await (ws.send_bytes(m) if isinstance(m, bytes) else ws.send_str(m))
            out.append(json.loads((await ws.receive(timeout=5)).data))
        await ws.send_str(last)  # valid: goes to the shell thread, no answer from here
        await asyncio.sleep(0.2)
    return out


async def _ws_status(url: str, origin: str | None = None, **headers: str) -> int:
    """101 if the websocket opens (and sends a decision), else the refusal's status."""
    try:
        async with aiohttp.ClientSession() as s, \
                s.ws_connect(url, origin=origin, headers=headers) as ws:
            await ws.send_str(DECISION)
            await asyncio.sleep(0.2)
            return 101
    except aiohttp.WSServerHandshakeError as exc:
        return exc.status


DECISION = '{"op": "respond", "request_id": "r", "decision": "approve"}'


def test_loopback_needs_the_token_too_and_bad_messages_get_a_reason() -> None:
    shell = _shell()
    shell.web.start()
    try:
        url, token = shell.web.url, shell.web.token
        assert url.startswith("http://127.0.0.1:") and f"?token={token}" in url
        assert len(token) >= 16 and token != _shell().web.token  # one per console
        assert asyncio.run(_get(url)) == 200
        status, why = asyncio.run(_refusal(_base(url)))
        assert status == 403 and "token" in why and len(why.strip().splitlines()) == 1
        assert asyncio.run(_get(_base(url) + "?token=wrong")) == 403
        assert asyncio.run(_get(_base(url) + "?token=w%C3%A9")) == 403  # not ASCII
        # without the token the websocket does not open, with or without an Origin
        own = _base(url).rstrip("/")
        assert asyncio.run(_ws_status(_ws_url(url, None))) == 403
        assert asyncio.run(_ws_status(_ws_url(url, None), origin=own)) == 403
        assert asyncio.run(_ws_status(_ws_url(url, "wrong"), origin=own)) == 403
        assert shell._actions.qsize() == 0
        replies = asyncio.run(_ws_exchange(_ws_url(url, token), ["{oops", b"\x00"], DECISION))
        assert [r["ok"] for r in replies] == [False, False]
        assert "not JSON" in replies[0]["message"]
        assert "binary" in replies[1]["message"]
        # the one valid message is queued for the shell thread, which is not running
        # here (the web side also queues ticks, so look at the action queue itself)
        assert shell._actions.qsize() == 1
    finally:
        shell.web.stop()


def test_a_foreign_origin_cannot_open_the_websocket_nor_send_a_decision() -> None:
    shell = _shell()
    shell.web.start()
    try:
        url, token = shell.web.url, shell.web.token
        port = int(_base(url).rsplit(":", 1)[1].strip("/"))
        ws = _ws_url(url, token)
        for origin in ("http://evil.example", f"http://evil.example:{port}",
                       f"http://127.0.0.1:{port + 1}", f"https://127.0.0.1:{port}",
                       f"http://127.0.0.2:{port}", "null", "file://"):
            assert asyncio.run(_ws_status(ws, origin=origin)) == 403, origin
        status, why = asyncio.run(_refusal(ws.replace("ws", "http", 1),
                                           Origin="http://evil.example",
                                           Connection="Upgrade", Upgrade="websocket"))
        assert status == 403 and "Origin 'http://evil.example'" in why
        assert len(why.strip().splitlines()) == 1
        assert shell._actions.qsize() == 0  # no decision reached the shell
        # the page too refuses another site's requests
        assert asyncio.run(_get(url, Origin="http://evil.example")) == 403
        # its own origin, under either loopback name, and a client without an Origin
        # (with the token) get in
        for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}", None):
            assert asyncio.run(_ws_status(ws, origin=origin)) == 101, origin
        assert shell._actions.qsize() == 3
    finally:
        shell.web.stop()


def test_a_host_it_does_not_answer_to_is_refused() -> None:
    """DNS rebinding: a page of evil.example whose name resolves to the console's
    address names itself in `Host` (and `Origin`), and is refused."""
    shell = _shell()
    shell.web.start()
    try:
        url, token = shell.web.url, shell.web.token
        port = int(_base(url).rsplit(":", 1)[1].strip("/"))
        for host in ("evil.example", f"evil.example:{port}", f"127.0.0.1:{port + 1}",
                     f"x@127.0.0.1:{port}", "127.0.0.1"):
            status, why = asyncio.run(_refusal(url, Host=host))
            assert status == 403 and "Host" in why, host
        evil = f"http://evil.example:{port}"
        assert asyncio.run(_ws_status(_ws_url(url, token), origin=evil,
                                      Host=f"evil.example:{port}")) == 403
        assert asyncio.run(_ws_status(_ws_url(url, token),
                                      Host=f"evil.example:{port}")) == 403
        assert shell._actions.qsize() == 0
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LOCALHOST.:{port}"):
            assert asyncio.run(_get(url, Host=host)) == 200, host
    finally:
        shell.web.stop()


def test_the_token_guards_the_images() -> None:
    shell = _shell()
    shell.web.start()
    try:
        base, token = _base(shell.web.url), shell.web.token
        assert asyncio.run(_get(base + "img/nothing")) == 403
        assert asyncio.run(_get(base + f"img/nothing?token={token}")) == 404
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
        asyncio.run(run(_ws_url(shell.web.url, shell.web.token)))
    finally:
        shell.web.stop()
