"""A running session served to Foxglove live: `jisa view --live S --foxglove`.

The same fold as the export (`viewer.foxglove.FoxgloveProjection`), fed the events as
they arrive (`viewer.follow`); its messages go to the foxglove-sdk WebSocket server
instead of a file: one channel a topic, JSON messages, the JSON Schema the file's
channel has, log times the simulated stamps. The server tells its clients the simulated
time as it advances (the `time` capability), so Foxglove's clock is the messages' own.

A channel is advertised with its first message, so a client that joins late would wait
for the next of each: the last message of the channels that carry a state rather than
a happening (the grids, the SLAM result, the puzzle images: `LATCHED`) is sent again
whenever a client subscribes to one. At `session.end`, and when the viewer stops, the
grids not yet sent go out (`FoxgloveProjection.finish`).

The server's callbacks run on its own threads: they only queue, the follower's thread
does the sending."""

from __future__ import annotations

import logging
import queue
import re

import foxglove
from foxglove.websocket import Capability, ChannelView, Client, ServerListener, WebSocketServer

from agents.runtime.bus import BusConfig
from bus_schema import Envelope
from bus_schema.events import SessionEnd
from viewer.follow import follow
from viewer.foxglove import (
    COMPRESSED_IMAGE,
    GRID,
    POSES_IN_FRAME,
    FoxgloveProjection,
    Message,
    encode,
    schema_data,
)

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
"""Loopback: the server is reachable from this machine only, unless told otherwise."""
DEFAULT_PORT = 8765
"""Foxglove's own default for a WebSocket connection."""
LATCHED = frozenset({GRID, POSES_IN_FRAME, COMPRESSED_IMAGE})
"""The schemas whose last message a subscribing client is sent again."""


class FoxgloveServeError(Exception):
    """The WebSocket server did not start (the address is taken or not this host's)."""


class _Subscriptions(ServerListener):
    """The server's listener: which channels clients have subscribed to, for the
    follower's thread to answer (the other callbacks keep the protocol's defaults,
    which do nothing)."""

    def __init__(self) -> None:
        self.channels: queue.SimpleQueue[int] = queue.SimpleQueue()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.channels.put(channel.id)


class FoxgloveServer:
    """The live sink: the foxglove-sdk WebSocket server with a channel per topic, in a
    context of its own (nothing else the process logs reaches it). `start` binds it."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 name: str = "jisa") -> None:
        self.host, self.port, self.name = host, port, name
        self._context = foxglove.Context()
        self._listener = _Subscriptions()
        self._server: WebSocketServer | None = None
        self._channels: dict[str, foxglove.Channel] = {}
        self._by_id: dict[int, foxglove.Channel] = {}
        self._latest: dict[int, tuple[int, bytes]] = {}
        self._time_ns = -1
        self.sent = 0
        """How many messages were handed to the channels (whether anyone watched)."""

    def start(self) -> FoxgloveServer:
        if not log.isEnabledFor(logging.DEBUG):
            # The SDK's own records of its connections (server started, client
            # registered) would come before the line that says where to connect: they
            # are for -v; its warnings and errors stay.
            logging.getLogger("foxglove").setLevel(logging.WARNING)
        try:
            self._server = foxglove.start_server(
                name=self.name, host=self.host, port=self.port, context=self._context,
                capabilities=[Capability.Time], server_listener=self._listener)
        except RuntimeError as exc:  # "FoxgloveError: Failed to bind port: <why> (os error N)"
            why = re.sub(r" \(os error \d+\)$", "", str(exc).rpartition(": ")[2]) or str(exc)
            raise FoxgloveServeError(
                f"cannot serve Foxglove on {self._address(self.port)}: {why}") from None
        return self

    def _address(self, port: int) -> str:
        return f"[{self.host}]:{port}" if ":" in self.host else f"{self.host}:{port}"

    def _started(self) -> WebSocketServer:
        assert self._server is not None, "start the server first"
        return self._server

    @property
    def url(self) -> str:
        """Where Foxglove connects (Open connection > Foxglove WebSocket)."""
        return f"ws://{self._address(self._started().port)}"

    @property
    def app_url(self) -> str | None:
        """The Foxglove web app's address with this server as its data source."""
        return self._started().app_url()

    def send(self, m: Message) -> None:
        """Log `m` on its topic's channel (advertised with its first message)."""
        channel = self._channels.get(m.topic)
        if channel is None:
            channel = self._channels[m.topic] = foxglove.Channel(
                m.topic, message_encoding="json", context=self._context,
                schema=foxglove.Schema(name=m.schema, encoding="jsonschema",
                                       data=schema_data(m.schema)))
            self._by_id[channel.id()] = channel
        latched = m.schema in LATCHED
        if latched or channel.has_sinks():  # no JSON for a channel nobody watches
            data = encode(m)
            if latched:
                self._latest[channel.id()] = (m.log_time_ns, data)
            channel.log(data, log_time=m.log_time_ns)
        self.sent += 1

    def watched(self, topic: str) -> bool:
        """Whether a client subscribes to `topic`."""
        channel = self._channels.get(topic)
        return channel is not None and channel.has_sinks()

    def tick(self, stamp_ns: int) -> None:
        """The simulated time has reached `stamp_ns` (told to the clients once)."""
        if stamp_ns > self._time_ns:
            self._time_ns = stamp_ns
            self._started().broadcast_time(stamp_ns)

    def answer_subscriptions(self) -> None:
        """Send again the last message of each latched channel a client has subscribed
        to since the last call."""
        while True:
            try:
                cid = self._listener.channels.get_nowait()
            except queue.Empty:
                return
            if cid in self._latest:
                log_time, data = self._latest[cid]
                self._by_id[cid].log(data, log_time=log_time)

    def stop(self) -> None:
        if self._server is not None:
            self._server.stop()
            self._server = None


def serve_live(session: str, bus: BusConfig, server: FoxgloveServer,
               grid_every_ns: int = 1_000_000_000, viewer_id: str = "viewer") -> int:
    """Serve session `session` on the started `server` until SIGINT or SIGTERM; returns
    how many events were projected."""
    fold = FoxgloveProjection(grid_every_ns)
    n = 0

    def on_event(env: Envelope) -> None:
        nonlocal n
        server.answer_subscriptions()
        server.tick(env.stamp_ns)  # the clock first, then what happened at its time
        for m in fold.project(env):
            server.send(m)
        if isinstance(env.body, SessionEnd):  # a viewer left running shows the last maps
            for m in fold.finish():
                server.send(m)
        n += 1

    log.info("serving session %s to Foxglove at %s", session, server.url)
    follow(session, bus, on_event, server.answer_subscriptions, viewer_id)
    for m in fold.finish():
        server.send(m)
    return n
