"""Streams a run's channels live to the Foxglove app over foxglove-sdk's WebSocket server, on 127.0.0.1 only."""

from __future__ import annotations

import asyncio
import logging
import re
import threading

import foxglove

from logs import topics
from logs.errors import LiveError

logger = logging.getLogger(__name__)

LIVE_HOST = "127.0.0.1"  # never another interface: the live view is for this machine's Foxglove app
DEFAULT_LIVE_PORT = 8765
# The Foxglove WebSocket protocol's name. foxglove-sdk (since 2025) accepts only its own name for
# the same protocol, so the server's front door renames one into the other during the handshake
# and then passes the bytes through untouched.
SUBPROTOCOL = "foxglove.websocket.v1"
SDK_SUBPROTOCOL = "foxglove.sdk.v1"
_MAX_HANDSHAKE_BYTES = 64 * 1024
# as avops vehicle's link: at most 32 clients; one that has not finished its WebSocket handshake within
# 5 s is closed, and a new client arriving when 32 are connected closes the oldest such one (else the
# oldest viewer). asyncio's own accept backs off for a second when out of descriptors and logs it.
_MAX_CLIENTS = 32
_HANDSHAKE_TIMEOUT_S = 5.0
_PROTOCOL_HEADER = re.compile(rb"(?im)^(sec-websocket-protocol:)([^\r\n]*)")


def _rename_protocols(head: bytes, old: str, new: str) -> tuple[bytes, bool]:
    """Replace subprotocol `old` by `new` in an HTTP head's Sec-WebSocket-Protocol headers."""
    changed = False

    def replace(match: re.Match[bytes]) -> bytes:
        nonlocal changed
        names = [n.strip() for n in match.group(2).decode("latin-1").split(",")]
        if old not in names or new in names:
            return match.group(0)
        changed = True
        return match.group(1) + b" " + ", ".join(new if n == old else n for n in names).encode("latin-1")

    return _PROTOCOL_HEADER.sub(replace, head), changed


class _FrontDoor:
    """A loopback TCP relay in front of the SDK's server that also accepts foxglove.websocket.v1."""

    def __init__(self, port: int, upstream_port: int) -> None:
        self._port = port
        self._upstream_port = upstream_port
        self._loop = asyncio.new_event_loop()
        self._server: asyncio.base_events.Server | None = None
        self._clients: dict[asyncio.Task[None], bool] = {}  # connection -> handshake done, oldest first
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="foxglove-live-frontdoor", daemon=True)
        self.port = 0

    def start(self) -> None:
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            raise self._error
        if not self._ready.is_set():
            raise LiveError(f"the live view did not start listening on {LIVE_HOST}:{self._port} within 10 s")

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._server = self._loop.run_until_complete(asyncio.start_server(self._serve, LIVE_HOST, self._port))
        except OSError as exc:
            self._error = LiveError(f"cannot serve the live view on {LIVE_HOST}:{self._port}: {exc.strerror or exc}")
            self._ready.set()
            return
        self.port = self._server.sockets[0].getsockname()[1]
        self._ready.set()
        try:
            self._loop.run_forever()
        finally:
            self._loop.close()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        if len(self._clients) >= _MAX_CLIENTS:
            victim = next((t for t, done in self._clients.items() if not done), None) or next(iter(self._clients))
            logger.info("live view: %d clients connected, closing the oldest %s", _MAX_CLIENTS,
                        "viewer" if self._clients[victim] else "unfinished handshake")
            del self._clients[victim]
            victim.cancel()
        self._clients[task] = False
        upstream_writer: asyncio.StreamWriter | None = None
        try:
            request = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), _HANDSHAKE_TIMEOUT_S)
            if len(request) > _MAX_HANDSHAKE_BYTES:
                return
            request, renamed = _rename_protocols(request, SUBPROTOCOL, SDK_SUBPROTOCOL)
            upstream_reader, upstream_writer = await asyncio.open_connection(LIVE_HOST, self._upstream_port)
            upstream_writer.write(request)
            await upstream_writer.drain()
            response = await asyncio.wait_for(upstream_reader.readuntil(b"\r\n\r\n"), _HANDSHAKE_TIMEOUT_S)
            if renamed:
                response, _ = _rename_protocols(response, SDK_SUBPROTOCOL, SUBPROTOCOL)
            writer.write(response)
            await writer.drain()
            if task in self._clients:
                self._clients[task] = True
            await asyncio.gather(_pipe(reader, upstream_writer), _pipe(upstream_reader, writer))
        except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, asyncio.TimeoutError, ConnectionError) as exc:
            logger.debug("live connection closed: %s", exc)
        finally:
            for w in (writer, upstream_writer):
                if w is not None:
                    w.close()
            self._clients.pop(task, None)

    def stop(self) -> None:
        if not self._thread.is_alive():
            return

        def shutdown() -> None:
            if self._server is not None:
                self._server.close()
            for task in list(self._clients):
                task.cancel()
            self._loop.call_later(0.05, self._loop.stop)

        self._loop.call_soon_threadsafe(shutdown)
        self._thread.join(5.0)


async def _pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
    try:
        while data := await reader.read(65536):
            writer.write(data)
            await writer.drain()
    finally:
        if writer.can_write_eof():
            try:
                writer.write_eof()
            except OSError:
                pass  # the peer is already gone; the other direction ends the connection


class LiveServer:
    """A Foxglove WebSocket server publishing avops channels on 127.0.0.1.

    Clients connect with subprotocol foxglove.websocket.v1 (or foxglove.sdk.v1, the SDK's name
    for the same protocol). Give the server to `Recorder(..., live=server)` and every recorded
    message is streamed as well, on the same topic with the same JSON and schema; channels are
    advertised as they first appear. `port=0` picks a free port (read it back from `.port`).
    Use as a context manager.
    """

    def __init__(self, port: int = DEFAULT_LIVE_PORT, *, name: str = "avops") -> None:
        if not 0 <= port <= 65535:
            raise LiveError(f"--live-port: expected a port 0..65535, found {port}")
        self._requested_port = port
        self._name = name
        self._context = foxglove.Context()  # our own: nothing else logged in this process leaks in
        self._channels: dict[str, foxglove.Channel] = {}
        self._lock = threading.Lock()
        self._server: foxglove.WebSocketServer | None = None
        self._door: _FrontDoor | None = None

    def __enter__(self) -> LiveServer:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def start(self) -> None:
        """Start listening on 127.0.0.1:port."""
        if self._server is not None:
            return
        try:
            # the SDK's own server listens on a free loopback port behind the front door
            self._server = foxglove.start_server(name=self._name, host=LIVE_HOST, port=0, context=self._context)
        except Exception as exc:  # the SDK raises its own runtime errors; say where
            raise LiveError(f"cannot start the Foxglove WebSocket server on {LIVE_HOST}: {exc}") from exc
        door = _FrontDoor(self._requested_port, int(self._server.port))
        try:
            door.start()
        except BaseException:
            self._server.stop()
            self._server = None
            raise
        self._door = door
        logger.info("live view on %s (subprotocol %s)", self.url, SUBPROTOCOL)

    @property
    def port(self) -> int:
        """The port clients connect to."""
        if self._door is None:
            raise LiveError("the live server is not running")
        return self._door.port

    @property
    def url(self) -> str:
        """ws:// address for Foxglove's "Open connection" dialog."""
        return f"ws://{LIVE_HOST}:{self.port}"

    def _channel(self, topic: str, schema_name: str) -> foxglove.Channel:
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                schema = foxglove.Schema(name=schema_name, encoding=topics.SCHEMA_ENCODING, data=topics.schema_bytes(schema_name))
                channel = foxglove.Channel(topic, schema=schema, message_encoding=topics.MESSAGE_ENCODING, context=self._context)
                self._channels[topic] = channel
            return channel

    def publish(self, topic: str, schema_name: str, data: bytes, log_time_ns: int) -> None:
        """Send one JSON message of `topic` to every subscribed client (dropped when none is)."""
        if self._server is None:
            return
        channel = self._channels.get(topic) or self._channel(topic, schema_name)
        channel.log(data, log_time=log_time_ns)

    def stop(self) -> None:
        """Stop the server and close its channels; idempotent."""
        server, self._server = self._server, None
        door, self._door = self._door, None
        if door is not None:
            door.stop()
        if server is None:
            return
        with self._lock:
            for channel in self._channels.values():
                channel.close()
            self._channels.clear()
        server.stop()
