"""`avops vehicle` over UDP (--connect udpout), and a vehicle that cannot keep its pace says so."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time

import mavlink_client as mc

mavlink = mc.mavlink


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_connect_udpout_reaches_a_ground_station_and_takes_an_upload() -> None:
    """With --connect udpout:HOST:PORT the vehicle sends to a listening ground station and answers it there."""
    port = _free_udp_port()
    conn = mc.mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    proc = subprocess.Popen([sys.executable, "-m", "mission", "vehicle", "--lat-deg", "47", "--lon-deg", "8",
                             "--alt-m", "1000", "--heading-deg", "0", "--sysid", "7",
                             "--connect", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    vehicle = mc.VehicleProcess(proc, port)
    try:
        assert proc.stdout.readline().strip() == f"connecting udpout:127.0.0.1:{port}"
        hb = conn.wait_heartbeat(timeout=30)
        assert hb is not None and hb.get_srcSystem() == 7
        conn.target_system, conn.target_component = 7, hb.get_srcComponent()
        items = [mc.home_item(47.0, 8.0, 1000.0), mc.waypoint(1, 47.01, 8.0, 1000.0)]
        mc.upload(conn, items)
        assert mc.same_items(items, mc.download(conn))
    finally:
        vehicle.stop()
        conn.close()


def test_a_vehicle_behind_its_pace_reports_its_lag() -> None:
    """At x10000 (far beyond JSBSim's speed) the vehicle says it is lagging and its state carries the lag."""
    # the clock starts in 5 s, when this client listens: the first lag report comes within milliseconds
    vehicle = mc.start_vehicle("--duration-s", "600", "--state-json", "--epoch-unix-s", repr(time.time() + 5.0),
                               alt=1000.0, speedup=10000.0)
    texts = []
    try:
        conn = mc.connect(vehicle.port)
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not any("Lagging" in t for t in texts):
            msg = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=1.0)
            if msg is not None:
                texts.append(msg.text)
        conn.close()
        vehicle.proc.wait(60)  # it ends by itself after 600 simulated seconds
    finally:
        vehicle.stop()
    assert any("Lagging" in t and "x10000" in t for t in texts), texts
    state = json.loads(vehicle.final_stdout.strip().splitlines()[-1])
    assert state["sim_time_s"] >= 600.0
    assert state["max_lag_s"] > 100.0  # it cannot do 10000x: it was minutes (simulated) behind


def test_a_vehicle_flown_into_the_ground_is_lost_and_keeps_answering() -> None:
    """A mission below ground ends in a crash: STATUSTEXT, MAV_STATE_FLIGHT_TERMINATION, and the vehicle still
    answers the link (it does not exit)."""
    vehicle = mc.start_vehicle(alt=150.0, heading=90.0, speedup=50.0)
    try:
        conn = mc.connect(vehicle.port)
        items = [mc.home_item(47.0, 8.0, 150.0), mc.waypoint(1, 47.0, 8.2, -100.0)]  # 15 km away, 100 m below sea
        mc.upload(conn, items)
        assert mc.command_long(conn, mavlink.MAV_CMD_MISSION_START, 1, 0).result == mavlink.MAV_RESULT_ACCEPTED
        texts = []
        hb = None
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            msg = conn.recv_match(type=["STATUSTEXT", "HEARTBEAT"], blocking=True, timeout=1.0)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
            elif msg.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION:
                hb = msg
                break
        assert hb is not None and any(t.startswith("Crashed") for t in texts), texts
        assert mc.command_long(conn, mavlink.MAV_CMD_REQUEST_MESSAGE,
                               mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == mavlink.MAV_RESULT_ACCEPTED
        assert vehicle.proc.poll() is None
    finally:
        assert vehicle.stop() == 0
