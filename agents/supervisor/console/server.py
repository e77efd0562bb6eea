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

Config keys: `host` (127.0.0.1), `port` (0: a free port), `token` (the session's token,
required in the URL; generated when not given), `push_s` (0.2), `hosts` (more names the
console answers to, e.g. a DNS alias of the machine), `tls` (true: HTTPS on loopback too;
beyond loopback it is always HTTPS), `cert_dir` (where the self-signed certificate is
kept; default the user's config directory).

Every request is checked (`security.py`): its `Host` must be one the console answers to
(DNS rebinding), its `Origin`, when it has one, one of the console's own origins (a page
of another site cannot drive the console), and it must carry the token. The token guards
the page, the images and the websocket; the script and the style sheet are the same for
every console and hold nothing of the session, so they are served without it (the page
links them by plain relative URLs, and its script adds the token from its own URL to
everything it asks for). The refusals are 403s with a one-line reason.

Beyond loopback the console serves HTTPS, with a self-signed certificate made on first
use; the line that gives its URL also gives the certificate's SHA-256 fingerprint, for
the person to compare with the one the browser shows.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import queue
import secrets
import sys
import threading
import time
from importlib.resources import files
from pathlib import Path
from typing import Any
from urllib.parse import quote

from aiohttp import WSMsgType, web

from agents.grid.deltas import changed
from agents.runtime.reducer import Reducer
from agents.runtime.shell import NodeShell, ShellConfig

from .protocol import ProtocolError, UiAction, parse_message
from .reducer import ConsoleState, ConsoleSupervisor
from .security import (
    Certificate,
    Gate,
    certificate,
    default_cert_dir,
    is_loopback,
    served_names,
    url_host,
)
from .view import ImageCache, map_delta, map_keyframe, snapshot

log = logging.getLogger(__name__)

UI_KEY = "\x00console/ui"
TICK_KEY = "\x00console/tick"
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
        token = str(c.get("token", "") or "") or secrets.token_urlsafe(16)
        hosts = c.get("hosts", ())
        tls = bool(c.get("tls", False)) or not is_loopback(host)
        cert_dir = Path(str(c["cert_dir"])) if c.get("cert_dir") else default_cert_dir()
        self.web = WebServer(self, host, int(c.get("port", 0)), token,
                             float(c.get("push_s", 0.2)),
                             hosts=tuple(str(h) for h in ([hosts] if isinstance(hosts, str)
                                                          else hosts)),
                             cert_dir=cert_dir if tls else None)
        self.images = ImageCache()
        self._actions: queue.SimpleQueue[tuple[int, UiAction]] = queue.SimpleQueue()
        self._last_text = ""
        self._map_sent: Any = None
        self._want_keyframe: queue.SimpleQueue[int] = queue.SimpleQueue()
        self._waiting_keyframe: list[int] = []

    def run(self) -> None:
        self.web.start()
        print(self.web.announcement(self.cfg.agent_id), flush=True)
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
    def __init__(self, shell: ConsoleShell, host: str, port: int, token: str,
                 push_s: float, hosts: tuple[str, ...] = (),
                 cert_dir: Path | None = None) -> None:
        """`cert_dir`: serve HTTPS, with the certificate kept there (None: HTTP)."""
        if not token:
            raise ValueError("the console needs a token")
        self.shell, self.host, self.port, self.token, self.push_s = \
            shell, host, port, token, push_s
        self.names = served_names(host, hosts)
        """The names the console answers to (`Host`, and `Origin` with its scheme)."""
        self.cert_dir = cert_dir
        self.cert: Certificate | None = None
        self.gate: Gate | None = None
        self.refused: set[str] = set()
        """The reasons requests were refused for (each one is logged once)."""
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
        app = web.Application(middlewares=[self._guard])
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._static, name="static")
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/img/{key}", self._image)
        runner = web.AppRunner(app, shutdown_timeout=1.0)
        try:
            if self.cert_dir is not None:
                self.cert = certificate(self.cert_dir, self.host, self.names)
            loop.run_until_complete(runner.setup())
            site = web.TCPSite(runner, self.host, self.port,
                               ssl_context=self.cert.context() if self.cert else None)
            loop.run_until_complete(site.start())
            port = runner.addresses[0][1]
        except BaseException as exc:
            self._error = exc
            self._ready.set()
            return
        scheme = "https" if self.cert else "http"
        self.gate = Gate(scheme, port, self.names)
        self.url = (f"{scheme}://{url_host(self.host)}:{port}/"
                    f"?token={quote(self.token, safe='')}")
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

    def announcement(self, agent_id: str) -> str:
        """The line the console prints (to its log): `<agent>: console at URL`, and the
        certificate's fingerprint when it serves HTTPS (`read_console_from_log`)."""
        line = f"{agent_id}: console at {self.url}"
        if self.cert is not None:
            line += f" {FINGERPRINT_MARK}{self.cert.fingerprint}"
        return line

    # ------------------------------------------------------------ HTTP

    def refusal(self, request: web.Request) -> str | None:
        """Why a request is refused (see the module's docstring), or None."""
        gate = self.gate
        if gate is None:
            return "the console is starting"
        host = request.headers.get("Host")
        if not gate.host_ok(host):
            return f"this console does not answer to Host {host!r}"
        origin = request.headers.get("Origin")
        if origin is not None and not gate.origin_ok(origin):
            return f"Origin {origin!r} is not one of this console's origins"
        if request.match_info.route.name == "static":
            return None
        given = request.query.get("token", "").encode("utf-8", "replace")
        if not hmac.compare_digest(given, self.token.encode("utf-8")):
            return "this console needs its token: open the URL it printed (?token=...)"
        return None

    @web.middleware
    async def _guard(self, request: web.Request, handler: Any) -> web.StreamResponse:
        why = self.refusal(request)
        if why is not None:
            if why not in self.refused and len(self.refused) < 100:  # each reason once
                self.refused.add(why)
                log.warning("refused a request: %s", why)
            return web.Response(status=403, text=why + "\n")
        response: web.StreamResponse = await handler(request)
        return response

    async def _index(self, request: web.Request) -> web.StreamResponse:
        page = self._file("index.html")
        # the URL holds the token: no referrer, no cache, no framing by another page
        page.headers.update({"Referrer-Policy": "no-referrer", "Cache-Control": "no-store",
                             "X-Frame-Options": "DENY",
                             "Content-Security-Policy": "frame-ancestors 'none'"})
        return page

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
        png = self.shell.images.get(request.match_info["key"])
        if png is None:
            return web.Response(status=404)
        return web.Response(body=png, content_type="image/png",
                            headers={"Cache-Control": "private, max-age=3600"})

    async def _ws(self, request: web.Request) -> web.StreamResponse:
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


FINGERPRINT_MARK = "certificate SHA-256 "


def read_console_from_log(log: Path) -> tuple[str, str | None] | None:
    """The console's URL and its certificate's fingerprint (None over HTTP), once its
    log says them (`<agent>: console at URL [certificate SHA-256 FP]`)."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return None
    for line in text.splitlines():
        if ": console at " in line:
            rest = line.split(": console at ", 1)[1].strip()
            url, _, fp = rest.partition(" " + FINGERPRINT_MARK)
            if url:
                return url.strip(), fp.strip() or None
    return None


def read_url_from_log(log: Path) -> str | None:
    """The console's URL, once its log says it."""
    found = read_console_from_log(log)
    return found[0] if found else None


def echo_url_from_log(log: Path, timeout_s: float = 60.0) -> threading.Thread:
    """Print the console's URL (to stderr) as soon as its log has it, and the
    fingerprint of its certificate when it serves HTTPS, from a thread."""

    def watch() -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = read_console_from_log(log)
            if found:
                url, fp = found
                print(f"supervisor console: {url}", file=sys.stderr, flush=True)
                if fp:
                    print(f"  self-signed {FINGERPRINT_MARK}{fp}\n"
                          "  (check that the browser shows this fingerprint before you go "
                          "on)", file=sys.stderr, flush=True)
                return
            time.sleep(0.1)

    t = threading.Thread(target=watch, name="console-url", daemon=True)
    t.start()
    return t
