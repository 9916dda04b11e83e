"""Live view: a Foxglove WebSocket client on 127.0.0.1 subscribes to one vehicle's LocationFix and receives it while recording."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import threading
import time
from pathlib import Path

import jsonschema
import pytest
import websockets

from logs import topics
from logs.errors import LiveError
from logs.live import SDK_SUBPROTOCOL, SUBPROTOCOL, LiveServer
from logs.reader import load_run
from logs.recorder import Recorder

MESSAGE_DATA = 0x01  # ws-protocol binary opcode: subscription id (u32), log time (u64), payload
START_S = 1_797_000_000.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _subscribe_and_receive(url: str, subprotocol: str, topic: str, want: int) -> tuple[dict, list[tuple[int, int, dict]]]:
    """Connect, wait for `topic` to be advertised, subscribe, and collect `want` messages (bounded: 10 s)."""
    async with websockets.connect(url, subprotocols=[subprotocol], open_timeout=10) as ws:
        assert ws.subprotocol == subprotocol
        channels: dict[str, dict] = {}
        server_info = None
        deadline = time.monotonic() + 10
        while topic not in channels:
            frame = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "serverInfo":
                    server_info = op
                elif op["op"] == "advertise":
                    channels.update({c["topic"]: c for c in op["channels"]})
        channel = channels[topic]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 42, "channelId": channel["id"]}]}))
        received = []
        while len(received) < want:
            frame = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
            if isinstance(frame, bytes):
                opcode, subscription, log_time_ns = struct.unpack_from("<BIQ", frame)
                assert opcode == MESSAGE_DATA
                received.append((subscription, log_time_ns, json.loads(frame[13:])))
        assert server_info is not None
        return channel, received


@pytest.mark.parametrize("subprotocol", [SUBPROTOCOL, SDK_SUBPROTOCOL])
def test_client_receives_one_vehicles_fixes_while_recording(subprotocol: str, tmp_path: Path) -> None:
    """Subscribed to /vehicles/uav1/fix only, the client gets uav1's LocationFix messages as recorded, none of uav2's."""
    port = _free_port()
    stop = threading.Event()
    with LiveServer(port=port) as live, Recorder(tmp_path / "live.mcap", START_S, live=live) as rec:
        assert live.port == port and live.url == f"ws://127.0.0.1:{port}"
        rec.fix("uav1", 0.0, 47.0, 8.0, 100.0)
        rec.fix("uav2", 0.0, 46.0, 7.0, 90.0)

        def publish() -> None:
            i = 1
            while not stop.is_set() and i < 2000:  # bounded: 2000 x 10 ms at most
                rec.fix("uav1", i * 0.1, 47.0 + i * 1e-5, 8.0, 100.0)
                rec.fix("uav2", i * 0.1, 46.0, 7.0, 90.0)
                i += 1
                time.sleep(0.01)

        publisher = threading.Thread(target=publish)
        publisher.start()
        try:
            channel, received = asyncio.run(_subscribe_and_receive(live.url, subprotocol, topics.fix_topic("uav1"), want=10))
        finally:
            stop.set()
            publisher.join(10)
    assert channel["schemaName"] == topics.LOCATION_FIX and channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
    validator = jsonschema.Draft202012Validator(json.loads(channel["schema"]))
    times = []
    for subscription, log_time_ns, fix in received:
        assert subscription == 42 and fix["frame_id"] == "uav1"
        validator.validate(fix)
        assert log_time_ns == int(START_S * 1e9) + int(round(fix["time_s"] * 1e9))
        times.append(fix["time_s"])
    assert times == sorted(times) and len(set(times)) == len(times)
    # the file got the same messages as the live view
    track = load_run(tmp_path / "live.mcap").tracks["uav1"]
    assert set(times) <= set(track.time_s)


def test_live_server_refuses_a_taken_port() -> None:
    """A port already listened on gives LiveError (exit 2) naming the address."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(LiveError, match=rf"cannot serve the live view on 127\.0\.0\.1:{port}"):
            LiveServer(port=port).start()


def test_silent_connections_are_capped_and_closed_while_a_viewer_gets_in(monkeypatch, caplog) -> None:
    """At most 32 clients: 40 connections that never send a handshake close the oldest 8 as they come, a
    WebSocket viewer still gets in (closing one more), and the rest are closed after the handshake time."""
    from logs import live

    monkeypatch.setattr(live, "_HANDSHAKE_TIMEOUT_S", 2.0)
    caplog.set_level("INFO", logger="logs.live")
    with LiveServer(port=0) as server:
        silent = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(40)]
        for s in silent[:8]:
            s.settimeout(10.0)
            assert s.recv(1) == b""

        async def first_op() -> str:
            async with websockets.connect(server.url, subprotocols=[SUBPROTOCOL], open_timeout=10) as ws:
                return json.loads(await asyncio.wait_for(ws.recv(), 10))["op"]

        assert asyncio.run(first_op()) == "serverInfo"
        for s in silent[8:]:
            s.settimeout(10.0)
            assert s.recv(1) == b""
            s.close()
    closed = [r for r in caplog.records if "closing the oldest unfinished handshake" in r.getMessage()]
    assert len(closed) == 9
