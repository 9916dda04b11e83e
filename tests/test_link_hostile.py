"""Hostile clients on a listening link: idle floods, garbage, descriptors above 1024, EMFILE, replayed signatures."""

from __future__ import annotations

import fcntl
import json
import logging
import os
import resource
import socket
import subprocess
import sys
import time

import pytest

import mavlink_client as mc
from mission import link

mavlink = mc.mavlink
KEY = bytes(range(1, 33))
FLOOD_CONNECTIONS = 2000
GARBAGE_BYTES = 1 << 20


@pytest.fixture
def open_files(request):
    """Raise this process's open-file limit to `need` (the param) for the test, then put it back.

    Skipped (with the reason) when the hard limit is lower; under CI=true that fails instead.
    """
    need = request.param
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < need:
        reason = f"needs an open-file limit of {need}; the hard limit here is {hard} (raise it: ulimit -Hn)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{reason} (CI=true requires it)", pytrace=False)
        pytest.skip(reason)
    resource.setrlimit(resource.RLIMIT_NOFILE, (max(soft, need), hard))
    yield need
    resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))


def _open_fds() -> set[int]:
    fds = set()
    for name in os.listdir("/proc/self/fd"):
        try:
            fcntl.fcntl(int(name), fcntl.F_GETFD)  # the listing's own descriptor is closed by now
        except OSError:
            continue
        fds.add(int(name))
    return fds


def _pump(server: link.Link, until, timeout_s: float) -> list[link.Received]:
    got: list[link.Received] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not until(got):
        got += server.receive(0.01)
    return got


@pytest.mark.parametrize("open_files", [1400], indirect=True)
def test_links_work_with_descriptors_above_1024(open_files) -> None:
    """With 1100 descriptors already open, a server and a client link (sockets numbered above 1024) still talk:
    no select() bound."""
    fillers = [os.open(os.devnull, os.O_RDONLY) for _ in range(1100)]
    try:
        server = link.open_link("tcpin:127.0.0.1:0", src_system=1)
        client = link.open_link(server.address)
        assert min(server.fileno_list() + client.fileno_list()) > 1024
        client.send_message("PING", seq=7)
        got = _pump(server, lambda g: g, 3.0)
        assert [(r.msg.get_type(), r.msg.seq) for r in got] == [("PING", 7)]
        server.send_message("PING", peer=got[0].peer, seq=8)
        assert server.flush(1.0)
        link.select_links([client], 2.0)
        assert client.recv_match("PING", timeout_s=2.0).seq == 8
        client.close()
        server.close()
    finally:
        for fd in fillers:
            os.close(fd)


def test_accept_errors_free_a_descriptor_or_pause_and_are_logged_once(caplog) -> None:
    """Out of descriptors (EMFILE), a listening link closes a client that has sent nothing to take a new one;
    with only clients that spoke it stops watching the listener for a while (no busy loop); one log line for all."""
    caplog.set_level(logging.WARNING, logger="mission.link")
    server = link.open_link("tcpin:127.0.0.1:0")
    port = int(server.address.rsplit(":", 1)[1])
    hb = link.Encoder(9, 1).encode(link.message("HEARTBEAT", type=link.MAV_TYPE_GCS))
    # all connect before the limit is lowered (the kernel queues them until accepted); the speakers' HEARTBEAT
    # waits in their socket
    silent = [socket.create_connection(("127.0.0.1", port)) for _ in range(10)]
    speakers = [socket.create_connection(("127.0.0.1", port)) for _ in range(5)]
    for s in speakers:
        s.sendall(hb)
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    used = _open_fds()
    limit = next(n for n in range(1, soft) if sum(1 for fd in range(n) if fd not in used) == 3)
    resource.setrlimit(resource.RLIMIT_NOFILE, (limit, hard))
    try:
        t0 = time.monotonic()
        got = _pump(server, lambda g: False, 1.5)
        elapsed = time.monotonic() - t0
    finally:
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
    st = server.stats()
    # three descriptors: each silent client was closed for the next, then three speakers replaced the last silent
    # ones; the other two speakers wait in the kernel's queue
    assert len(got) == 3 and len(server.peer_ids()) == 3
    assert st.clients_closed == 10
    # 10 EMFILE that freed a descriptor, then one per pause: a busy loop would be thousands
    assert 11 <= st.accept_errors <= 10 + elapsed / link.clients._ACCEPT_PAUSE_S + 2
    lines = [r.getMessage() for r in caplog.records if "cannot accept" in r.getMessage()]
    assert len(lines) == 1 and "Too many open files" in lines[0]
    # descriptors back: the queued speakers are taken
    got = _pump(server, lambda g: len(g) >= 2, 3.0)
    assert len(got) == 2 and len(server.peer_ids()) == 5
    for s in silent + speakers:
        s.close()
    server.close()


# A separate process floods the vehicle (a thread of ours would hold the GIL while the ground station waits):
# N idle connections held open, then GARBAGE random bytes over 16 more connections; it prints "opened K" every
# 250 connections and "done" at the end, then holds its sockets until its stdin closes.
_FLOOD = r"""
import random, socket, sys
port, n, garbage = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
held, failed = [], 0
for i in range(n):
    s = socket.socket()
    s.settimeout(10.0)
    try:
        s.connect(("127.0.0.1", port))
        held.append(s)
    except OSError:
        failed += 1
        s.close()
    if (i + 1) % 250 == 0:
        print("opened", i + 1, flush=True)
junk = random.Random(14).randbytes(garbage)
sent = 0
for k in range(16):
    s = socket.create_connection(("127.0.0.1", port), timeout=10.0)
    held.append(s)
    chunk = junk[k * garbage // 16:(k + 1) * garbage // 16]
    try:
        s.sendall(chunk)
        sent += len(chunk)
    except OSError:
        pass
print("done", failed, sent, flush=True)
sys.stdin.read()
"""


def _signed_ground_station(port: int, deadline: float):
    """A signed mavutil ground station that speaks first (a HEARTBEAT at once, as ground stations do); reconnects
    until the vehicle answers a parameter read on it. Returns the connection and the number of attempts."""
    attempts = 0
    while time.monotonic() < deadline:
        attempts += 1
        try:
            conn = mc.mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                                 source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER, retries=0)
        except OSError:
            time.sleep(0.1)
            continue
        conn.setup_signing(KEY, sign_outgoing=True)
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        conn.target_system, conn.target_component = 1, 1
        conn.mav.param_request_read_send(1, 1, b"WP_RADIUS", -1)
        if conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0) is not None:
            return conn, attempts
        conn.close()
    raise AssertionError(f"no signed ground station got through in {attempts} attempts")


def _signed_set_mode(mode: int, *, link_id: int, timestamp: int) -> bytes:
    """A DO_SET_MODE to `mode` from 255/190, signed with KEY by a pymavlink encoder of its own."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=mavlink.MAV_COMP_ID_MISSIONPLANNER)
    mav.signing.secret_key, mav.signing.sign_outgoing = KEY, True
    mav.signing.link_id, mav.signing.timestamp = link_id, timestamp
    return mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                   mode, 0, 0, 0, 0, 0).pack(mav)


def _acked_on_own_connection(port: int, frame: bytes, wait_s: float) -> bool:
    """Send `frame` on a new connection; True when a COMMAND_ACK for DO_SET_MODE comes back on it within `wait_s`."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True  # the vehicle's signed packets are read without checking them
    with socket.create_connection(("127.0.0.1", port), timeout=wait_s) as sock:
        sock.sendall(frame)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                data = sock.recv(65536)
            except TimeoutError:
                break
            if not data:
                break
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                    return msg.result == mavlink.MAV_RESULT_ACCEPTED
    return False


def _mode_stays(conn, mode: int, seconds: float) -> bool:
    """True when every HEARTBEAT from the vehicle for `seconds` (and until one came, at most 20 s) shows `mode`."""
    t0 = time.monotonic()
    seen = 0
    while (time.monotonic() < t0 + seconds or not seen) and time.monotonic() < t0 + 20.0:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if hb is not None and hb.get_srcSystem() == 1:
            if hb.custom_mode != mode:
                return False
            seen += 1
    return seen > 0


def _wait_mode(conn, mode: int, timeout_s: float = 20.0) -> bool:
    return conn.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout_s,
                           condition=f"HEARTBEAT.custom_mode=={mode}") is not None


def _socket_fds(pid: int) -> int:
    n = 0
    for name in os.listdir(f"/proc/{pid}/fd"):
        try:
            n += os.readlink(f"/proc/{pid}/fd/{name}").startswith("socket:")
        except OSError:
            continue  # closed while we looked
    return n


@pytest.mark.slow
@pytest.mark.parametrize("open_files", [FLOOD_CONNECTIONS + 400], indirect=True)
def test_vehicle_survives_a_flood_and_rejects_replayed_and_future_signed_packets(open_files) -> None:
    """2000 idle connections and 1 MB of garbage on a signed `avops vehicle` (with a limit that would let it open
    them all): it stays up with at most 32 clients, a signed ground station gets in during the flood within 15 s
    and uploads a mission; a signed DO_SET_MODE captured on one connection and replayed on a new one is not
    obeyed, nor is one dated two minutes ahead, while the same command dated now is."""
    vehicle = mc.start_vehicle("--signing-key", KEY.hex(), "--state-json", alt=1000.0, speedup=1.0)
    flood = None
    try:
        pid = vehicle.proc.pid
        baseline = _socket_fds(pid)  # the listener
        flood = subprocess.Popen([sys.executable, "-c", _FLOOD, str(vehicle.port), str(FLOOD_CONNECTIONS),
                                  str(GARBAGE_BYTES)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert flood.stdout.readline().split() == ["opened", "250"]
        t0 = time.monotonic()
        gcs, attempts = _signed_ground_station(vehicle.port, t0 + 15.0)
        connect_s = time.monotonic() - t0
        most = _socket_fds(pid)
        items = [mc.home_item(47.0, 8.0, 1000.0)] + [mc.waypoint(i, 47.0 + 0.01 * i, 8.0, 1000.0) for i in range(1, 5)]
        mc.upload(gcs, items)
        line = flood.stdout.readline().split()
        while line and line[0] != "done":
            most = max(most, _socket_fds(pid))
            line = flood.stdout.readline().split()
        assert line, f"the flood stopped (vehicle exit code {vehicle.proc.poll()})"
        _, failed, sent = line
        most = max(most, _socket_fds(pid))
        assert int(sent) == GARBAGE_BYTES and int(failed) < FLOOD_CONNECTIONS // 2
        assert vehicle.proc.poll() is None
        assert most <= baseline + 32 + 1  # +1: a new connection is taken before one is closed for it
        assert mc.same_items(items, mc.download(gcs))
        print(f"ground station in after {connect_s:.1f} s ({attempts} attempts); at most {most - baseline} clients")

        # a signed command captured on the ground station's connection, obeyed there ...
        captured = gcs.mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                               mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, link.PlaneMode.RTL,
                                               0, 0, 0, 0, 0).pack(gcs.mav)
        gcs.write(captured)
        assert _wait_mode(gcs, link.PlaneMode.RTL)
        ack = mc.command_long(gcs, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                              link.PlaneMode.LOITER, timeout_s=10.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert _wait_mode(gcs, link.PlaneMode.LOITER)
        # ... and replayed on a new connection: no answer, the mode stays
        assert not _acked_on_own_connection(vehicle.port, captured, 1.5)
        assert _mode_stays(gcs, link.PlaneMode.LOITER, 1.5)
        # dated two minutes ahead, on a stream never seen: not obeyed; the same dated now: obeyed
        now = link.signing_timestamp_now()
        assert not _acked_on_own_connection(vehicle.port, _signed_set_mode(link.PlaneMode.RTL, link_id=200,
                                                                           timestamp=now + 12_000_000), 1.5)
        assert _mode_stays(gcs, link.PlaneMode.LOITER, 1.5)
        assert _acked_on_own_connection(vehicle.port, _signed_set_mode(link.PlaneMode.RTL, link_id=201,
                                                                       timestamp=now), 20.0)
        assert _wait_mode(gcs, link.PlaneMode.RTL)
        gcs.close()
    finally:
        if flood is not None:
            flood.stdin.close()
            flood.wait(10)
        code = vehicle.stop()
    assert code == 0, vehicle.final_stderr[-3000:]
    state = json.loads(vehicle.final_stdout.strip().splitlines()[-1])
    st = state["link"]
    assert st["bytes_received"] >= GARBAGE_BYTES and st["bad_packets"] > 1000  # the garbage was read and seen as such
    assert st["clients_closed"] >= FLOOD_CONNECTIONS - 32 - int(failed)
    assert st["signature_rejected"] >= 2
    assert "(a replay)" in vehicle.final_stderr and "s in the future" in vehicle.final_stderr
    assert state["handler_errors"] == 0 and state["mode"] == "RTL"
