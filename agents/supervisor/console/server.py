"""The console's web server, in the same process as its node shell.

The server (aiohttp, on its own thread with its own event loop) serves one static page
(`static/index.html`, with its script and style sheet under `/static/`), PNGs of the
views, and a websocket per open tab. A message from a tab is validated
(`protocol.parse_message`; a bad one is answered with an error to that tab and goes no
further), then handed to the shell thread, which calls the reducer's `act` and publishes
what it returns through the agent's output port, stamped with the shell's current time,
exactly like any other output. Every tab gets the same state snapshots, pushed by the
shell thread when something changed (at most every `push_s`), and the global map as
binary messages: a keyframe when the tab connects (or the grid changes shape), then
only the cells changed since the previous push.

Config keys: `host` (127.0.0.1), `port` (0: a free port), `token` (required in the URL
when `host` is not a loopback address; generated when not given), `push_s` (0.2).
The token guards the page, the images and the websocket; the script and the style sheet
are the same for every console and hold nothing of the session, so they are served
without it (the page links them by plain relative URLs, and its script adds the token
from its own URL to everything it asks for).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import queue
import secrets
import sys
import threading
import time
from importlib.resources import files
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from agents.grid.deltas import changed
from agents.runtime.reducer import Reducer
from agents.runtime.shell import NodeShell, ShellConfig

from .protocol import ProtocolError, UiAction, parse_message
from .reducer import ConsoleState, ConsoleSupervisor
from .view import ImageCache, map_delta, map_keyframe, snapshot

UI_KEY = "\x00console/ui"
TICK_KEY = "\x00console/tick"
LOOPBACK = ("127.0.0.1", "localhost", "::1")
STATIC_TYPES = {"index.html": "text/html", "console.js": "text/javascript",
                "console.css": "text/css"}
"""The page's files (package data under `static/`) and their content types."""


def static_file(name: str) -> bytes:
    """One of the page's files, read as package data, so that it is found wherever the
    package is installed (a source tree, an editable install or a wheel)."""
    return (files("agents.supervisor.console") / "static" / name).read_bytes()


class ConsoleShell(NodeShell):
    def __init__(self, reducer: Reducer[Any], cfg: ShellConfig) -> None:
        super().__init__(reducer, cfg)
        assert isinstance(reducer, ConsoleSupervisor)
        self.console = reducer
        c = cfg.config
        host = str(c.get("host", "127.0.0.1"))
        token = str(c.get("token", "") or "")
        if host not in LOOPBACK and not token:
            token = secrets.token_urlsafe(16)
        self.web = WebServer(self, host, int(c.get("port", 0)), token or None,
                             float(c.get("push_s", 0.2)))
        self.images = ImageCache()
        self._actions: queue.SimpleQueue[tuple[int, UiAction]] = queue.SimpleQueue()
        self._last_text = ""
        self._map_sent: Any = None
        self._want_keyframe: queue.SimpleQueue[int] = queue.SimpleQueue()
        self._waiting_keyframe: list[int] = []

    def run(self) -> None:
        self.web.start()
        print(f"{self.cfg.agent_id}: console at {self.web.url}", flush=True)
        try:
            super().run()
        finally:
            self.web.stop()

    # ------------------------------------------------------------ from the web thread

    def submit(self, client: int, action: UiAction) -> None:
        self._actions.put((client, action))
        self._inbox.put((UI_KEY, b""))

    def tick(self) -> None:
        self._inbox.put((TICK_KEY, b""))

    def want_keyframe(self, client: int) -> None:
        self._want_keyframe.put(client)

    # ------------------------------------------------------------ on the shell thread

    def handle(self, key: str, data: bytes) -> None:
        if key == UI_KEY:
            self._act(*self._actions.get_nowait())
        elif key == TICK_KEY:
            self.push()
        else:
            super().handle(key, data)

    def _act(self, client: int, action: UiAction) -> None:
        if self.state is None or self.port is None:
            self.web.reply(client, False, "the console is not connected to the session yet")
            return
        self.state, outputs, why = self.console.act(self.state, action, self.now_ns)
        for body in outputs:
            env = self.port.emit(body, self.now_ns)
            self.web.reply(client, True, f"sent {env.kind} #{env.seq}",
                           sent={"kind": env.kind, "seq": env.seq, "wall_ns": env.wall_ns})
        if why is not None:
            self.web.reply(client, False, why)
        self.push()

    def push(self) -> None:
        if self.state is None:
            return
        text = json.dumps(snapshot(self.state, self.now_ns, self.images, time.time_ns()))
        if text != self._last_text:
            self._last_text = text
            self.web.broadcast(text)
        self.push_map()

    def push_map(self) -> None:
        """The map's changed cells to the tabs that have its keyframe, then a keyframe
        to the tabs that have just connected (in this order on the web thread's loop, so
        a new tab's keyframe already holds the cells of the delta it did not get)."""
        sv = self.console_state().slam
        grid = sv.grid
        while True:
            try:
                self._waiting_keyframe.append(self._want_keyframe.get_nowait())
            except queue.Empty:
                break
        if grid is None:
            return
        sent = self._map_sent
        if sent is None or sent.shape != grid.shape:
            self.web.broadcast_binary(map_keyframe(grid, sv.map_seq), keyframe=True)
            self._waiting_keyframe.clear()
        elif sent is not grid:
            index = changed(sent, grid)
            if index.size:
                self.web.broadcast_binary(map_delta(grid, index, sv.map_seq), keyframe=False)
        self._map_sent = grid
        if self._waiting_keyframe:
            key = map_keyframe(grid, sv.map_seq)
            for client in self._waiting_keyframe:
                self.web.send_keyframe(client, key)
            self._waiting_keyframe.clear()

    def console_state(self) -> ConsoleState:
        assert isinstance(self.state, ConsoleState)
        return self.state


class WebServer:
    def __init__(self, shell: ConsoleShell, host: str, port: int, token: str | None,
                 push_s: float) -> None:
        self.shell, self.host, self.port, self.token, self.push_s = \
            shell, host, port, token, push_s
        self.url = ""
        self.clients: dict[int, web.WebSocketResponse] = {}
        self.map_synced: set[int] = set()
        """Tabs that have the map's keyframe (touched on the web thread only)."""
        self.last_state = ""
        self.static = {name: static_file(name) for name in STATIC_TYPES}
        """The page's files, read once: a missing one fails here, not in a tab."""
        self._next_client = 0
        self._loop = asyncio.new_event_loop()
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    # ------------------------------------------------------------ lifecycle

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="console-web", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            raise RuntimeError(f"console web server failed: {self._error}") from self._error
        if not self.url:
            raise RuntimeError("console web server did not start in 10 s")

    def stop(self) -> None:
        if self._thread is not None and self._loop.is_running():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=3.0)

    def _run(self) -> None:
        loop = self._loop
        asyncio.set_event_loop(loop)
        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/img/{key}", self._image)
        runner = web.AppRunner(app, shutdown_timeout=1.0)
        try:
            loop.run_until_complete(runner.setup())
            site = web.TCPSite(runner, self.host, self.port)
            loop.run_until_complete(site.start())
            port = runner.addresses[0][1]
        except BaseException as exc:
            self._error = exc
            self._ready.set()
            return
        host = f"[{self.host}]" if ":" in self.host else self.host
        self.url = f"http://{host}:{port}/" + (f"?token={self.token}" if self.token else "")
        ticker = loop.create_task(self._ticker())
        self._ready.set()
        try:
            loop.run_forever()
        finally:
            ticker.cancel()
            for ws in list(self.clients.values()):
                loop.run_until_complete(ws.close())
            loop.run_until_complete(runner.cleanup())

    async def _ticker(self) -> None:
        while True:
            self.shell.tick()
            await asyncio.sleep(self.push_s)

    # ------------------------------------------------------------ HTTP

    def _allowed(self, request: web.Request) -> bool:
        if self.token is None:
            return True
        return hmac.compare_digest(request.query.get("token", ""), self.token)

    async def _index(self, request: web.Request) -> web.StreamResponse:
        if not self._allowed(request):
            return web.Response(status=403, text="this console needs ?token=... in its URL")
        return self._file("index.html")

    async def _static(self, request: web.Request) -> web.StreamResponse:
        """The page's script and style sheet (no token: see the module's docstring)."""
        name = request.match_info["name"]
        if name == "index.html" or name not in self.static:
            return web.Response(status=404)
        return self._file(name)

    def _file(self, name: str) -> web.Response:
        return web.Response(body=self.static[name], content_type=STATIC_TYPES[name],
                            charset="utf-8")

    async def _image(self, request: web.Request) -> web.StreamResponse:
        if not self._allowed(request):
            return web.Response(status=403)
        png = self.shell.images.get(request.match_info["key"])
        if png is None:
            return web.Response(status=404)
        return web.Response(body=png, content_type="image/png",
                            headers={"Cache-Control": "max-age=3600"})

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        if not self._allowed(request):
            return web.Response(status=403)
        ws = web.WebSocketResponse(max_msg_size=1 << 20, heartbeat=20.0, compress=False)
        await ws.prepare(request)
        client = self._next_client = self._next_client + 1
        self.clients[client] = ws
        if self.last_state:
            await ws.send_str(self.last_state)
        self.shell.want_keyframe(client)
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    try:
                        action = parse_message(msg.data)
                    except ProtocolError as exc:
                        await ws.send_json({"type": "result", "ok": False,
                                            "message": f"rejected by the console: {exc}"})
                        continue
                    self.shell.submit(client, action)
                elif msg.type == WSMsgType.BINARY:
                    await ws.send_json({"type": "result", "ok": False, "message":
                                        "rejected by the console: binary messages are not "
                                        "accepted"})
        finally:
            self.clients.pop(client, None)
            self.map_synced.discard(client)
        return ws

    # ------------------------------------------------------------ from the shell thread

    def broadcast(self, text: str) -> None:
        def send() -> None:
            self.last_state = text
            for ws in list(self.clients.values()):
                if not ws.closed:
                    self._loop.create_task(ws.send_str(text))

        self._call(send)

    def broadcast_binary(self, data: bytes, keyframe: bool) -> None:
        """A map message to every tab that has the keyframe (a keyframe: to every tab)."""

        def send() -> None:
            for client, ws in list(self.clients.items()):
                if ws.closed or not (keyframe or client in self.map_synced):
                    continue
                self.map_synced.add(client)
                self._loop.create_task(ws.send_bytes(data))

        self._call(send)

    def send_keyframe(self, client: int, data: bytes) -> None:
        def send() -> None:
            ws = self.clients.get(client)
            if ws is not None and not ws.closed:
                self.map_synced.add(client)
                self._loop.create_task(ws.send_bytes(data))

        self._call(send)

    def reply(self, client: int, ok: bool, message: str, **extra: Any) -> None:
        text = json.dumps({"type": "result", "ok": ok, "message": message,
                           "t_wall": time.time(), **extra})

        def send() -> None:
            ws = self.clients.get(client)
            if ws is not None and not ws.closed:
                self._loop.create_task(ws.send_str(text))

        self._call(send)

    def _call(self, fn: Any) -> None:
        if self._loop.is_running():
            self._loop.call_soon_threadsafe(fn)


def read_url_from_log(log: Path) -> str | None:
    """The console's URL, once its log says it (`<agent>: console at URL`)."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return None
    for line in text.splitlines():
        if ": console at " in line:
            return line.split(": console at ", 1)[1].strip()
    return None


def echo_url_from_log(log: Path, timeout_s: float = 60.0) -> threading.Thread:
    """Print the console's URL (to stderr) as soon as its log has it, from a thread."""

    def watch() -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            url = read_url_from_log(log)
            if url:
                print(f"supervisor console: {url}", file=sys.stderr, flush=True)
                return
            time.sleep(0.1)

    t = threading.Thread(target=watch, name="console-url", daemon=True)
    t.start()
    return t
