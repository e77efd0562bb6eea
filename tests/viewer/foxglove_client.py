"""A client of the Foxglove WebSocket protocol, for the tests of `jisa view --live
--foxglove`: what the Foxglove app does when it opens a connection, spoken with aiohttp
on a thread of its own.

The foxglove-sdk server accepts the subprotocol `foxglove.sdk.v1` (the protocol of
`foxglove.websocket.v1` under its new name; the app offers both). Text frames are JSON
with an `op`: `serverInfo` first, `advertise` (channels: id, topic, encoding,
schemaName, schemaEncoding, schema), `unadvertise`, `status`; the client sends
`subscribe` ({id, channelId} pairs, the id its own). Binary frames start with an opcode:
0x01 messageData (subscription id u32 LE, log time u64 LE, payload), 0x02 time
(u64 LE nanoseconds)."""

from __future__ import annotations

import asyncio
import json
import re
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import aiohttp

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")


@dataclass
class Received:
    """What a client got: the frames in order, decoded."""

    protocol: str | None = None
    server_info: dict[str, Any] | None = None
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    """(channel id, log time, payload) of each messageData."""
    times: list[int] = field(default_factory=list)
    statuses: list[dict[str, Any]] = field(default_factory=list)
    closed: bool = False
    """The server closed the connection."""

    def on_topic(self, topic: str) -> list[tuple[int, dict[str, Any]]]:
        """(log time, JSON payload) of the messages of `topic`, in arrival order."""
        ids = {cid for cid, c in self.channels.items() if c["topic"] == topic}
        return [(t, json.loads(p)) for cid, t, p in self.messages if cid in ids]


class FoxgloveClient:
    """Connects to ws://HOST:PORT (retrying while the server is not up yet, until
    `connect_s`), subscribes to every advertised channel `wanted` accepts, and records
    everything until `stop()` or until the server closes the connection."""

    def __init__(self, port: int, host: str = "127.0.0.1", connect_s: float = 120.0,
                 wanted: Callable[[dict[str, Any]], bool] = lambda channel: True) -> None:
        self.url = f"ws://{host}:{port}"
        self.connect_s = connect_s
        self.wanted = wanted
        self.got = Received()
        self.lock = threading.Lock()
        self.connected = threading.Event()
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> FoxgloveClient:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 10.0) -> Received:
        self._stop.set()
        self._thread.join(timeout_s)
        assert not self._thread.is_alive(), "the client did not stop"
        if self.error is not None:
            raise self.error
        return self.got

    def wait(self, until: Callable[[Received], bool], timeout_s: float) -> bool:
        """Whether `until(received)` holds within `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if until(self.got):
                    return True
            if not self._thread.is_alive():
                break
            time.sleep(0.05)
        with self.lock:
            return until(self.got)

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # handed to the test's thread by stop()
            self.error = exc

    async def _main(self) -> None:
        async with aiohttp.ClientSession() as http:
            ws = await self._connect(http)
            if ws is None:
                return
            async with ws:
                self.got.protocol = ws.protocol
                self.connected.set()
                while not self._stop.is_set():
                    try:
                        msg = await ws.receive(timeout=0.2)
                    except TimeoutError:
                        continue
                    if msg.type == aiohttp.WSMsgType.TEXT:
                        await self._text(ws, json.loads(msg.data))
                    elif msg.type == aiohttp.WSMsgType.BINARY:
                        self._binary(msg.data)
                    else:  # closed by the server (or an error frame)
                        self.got.closed = True
                        return

    async def _connect(self, http: aiohttp.ClientSession
                       ) -> aiohttp.ClientWebSocketResponse | None:
        deadline = time.monotonic() + self.connect_s
        while not self._stop.is_set():
            try:
                return await http.ws_connect(self.url, protocols=SUBPROTOCOLS)
            except aiohttp.ClientConnectorError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.05)
        return None

    async def _subscribe(self, ws: aiohttp.ClientWebSocketResponse, ids: list[int]) -> None:
        if ids:  # the subscription id is the channel's: one subscription a channel
            await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": cid, "channelId": cid} for cid in ids]}))

    async def _text(self, ws: aiohttp.ClientWebSocketResponse, op: dict[str, Any]) -> None:
        with self.lock:
            if op["op"] == "serverInfo":
                self.got.server_info = op
            elif op["op"] == "advertise":
                for c in op["channels"]:
                    self.got.channels[c["id"]] = c
            elif op["op"] == "status":
                self.got.statuses.append(op)
        if op["op"] == "advertise":
            await self._subscribe(ws, [c["id"] for c in op["channels"] if self.wanted(c)])
        elif op["op"] == "status":
            # The SDK sends an advertisement before it records the channel as advertised
            # to this client: a subscription that comes back within that window is
            # refused. The channel exists; ask again.
            unknown = re.fullmatch(r"Unknown channel ID: (\d+)", op.get("message", ""))
            if unknown:
                await asyncio.sleep(0.01)
                await self._subscribe(ws, [int(unknown.group(1))])

    def _binary(self, data: bytes) -> None:
        with self.lock:
            if data[0] == 0x01:
                sub, log_time = struct.unpack_from("<IQ", data, 1)
                self.got.messages.append((sub, log_time, bytes(data[13:])))
            elif data[0] == 0x02:
                self.got.times.append(struct.unpack_from("<Q", data, 1)[0])
