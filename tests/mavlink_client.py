"""A plain-pymavlink ground-station client for the vehicle tests: start `avops vehicle`, upload/download with retries.

Tests may use pymavlink directly (the point is to check the vehicle against a client that is not
ours); library code goes through mission/link/mavlink.py.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402

from mission.items import MissionItem  # noqa: E402

mavlink = mavutil.mavlink


class UploadFailed(AssertionError):
    """Raised when an upload or download does not finish."""


@dataclass
class VehicleProcess:
    """An `avops vehicle` child process and its TCP port."""

    proc: subprocess.Popen
    port: int
    final_stdout: str = ""
    final_stderr: str = ""

    def stop(self) -> int:
        """Terminate (SIGTERM), kill after 5 s; keep what it printed afterwards; the exit code."""
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.final_stdout, self.final_stderr = self.proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.final_stdout, self.final_stderr = self.proc.communicate(timeout=5)
        return self.proc.returncode


def start_vehicle(*extra: str, lat: float = 47.0, lon: float = 8.0, alt: float = 1500.0, heading: float = 90.0,
                  speedup: float = 1.0, timeout_s: float = 30.0) -> VehicleProcess:
    """Start `python -m mission vehicle ... --listen tcp:127.0.0.1:0` and read its port from stdout."""
    cmd = [sys.executable, "-m", "mission", "vehicle", "--lat-deg", str(lat), "--lon-deg", str(lon),
           "--alt-m", str(alt), "--heading-deg", str(heading), "--listen", "tcp:127.0.0.1:0",
           "--speedup", str(speedup), "--parent-pid", str(os.getpid()), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + timeout_s
    line = proc.stdout.readline() if proc.stdout else ""
    if not line.startswith("listening tcp:127.0.0.1:") or time.monotonic() > deadline:
        proc.kill()
        err = proc.stderr.read() if proc.stderr else ""
        raise AssertionError(f"vehicle did not start: {line!r} {err}")
    return VehicleProcess(proc, int(line.strip().rsplit(":", 1)[1]))


def connect(port: int, *, signing_key: bytes | None = None, source_system: int = 255,
            timeout_s: float = 10.0):
    """A mavutil connection to the vehicle on `port`, after its first heartbeat."""
    conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=source_system,
                                      source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER)
    if signing_key is not None:
        conn.setup_signing(signing_key, sign_outgoing=True)
    # speak first, as ground stations do: a client silent for 5 s is closed (mission.link.HANDSHAKE_S)
    conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    hb = conn.wait_heartbeat(timeout=timeout_s)
    if hb is None:
        raise AssertionError("no heartbeat from the vehicle")
    conn.target_system = hb.get_srcSystem()
    conn.target_component = hb.get_srcComponent()
    return conn


def item_message(conn, item: MissionItem):
    """The MISSION_ITEM_INT of `item` addressed to the connection's target."""
    return conn.mav.mission_item_int_encode(
        conn.target_system, conn.target_component, item.seq, item.frame, item.command, item.current,
        item.autocontinue, item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
        item.mission_type)


def upload(conn, items: list[MissionItem], *, retry_s: float = 0.3, timeout_s: float = 30.0) -> float:
    """Upload `items` with the mission protocol, retrying under loss; returns the seconds it took.

    Answers MISSION_REQUEST_INT and MISSION_REQUEST; re-sends MISSION_COUNT until the first request
    and the last item until the final ACK. Raises UploadFailed on a NACK or timeout.
    """
    t0 = time.monotonic()
    deadline = t0 + timeout_s
    count = len(items)
    conn.mav.mission_count_send(conn.target_system, conn.target_component, count, mavlink.MAV_MISSION_TYPE_MISSION)
    last_sent: int | None = None
    last_activity = time.monotonic()
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                              timeout=retry_s)
        if msg is None or msg.get_srcSystem() != conn.target_system:
            if time.monotonic() - last_activity >= retry_s:
                last_activity = time.monotonic()
                if last_sent is None:
                    conn.mav.mission_count_send(conn.target_system, conn.target_component, count,
                                                mavlink.MAV_MISSION_TYPE_MISSION)
                else:
                    conn.mav.send(item_message(conn, items[last_sent]))
            continue
        last_activity = time.monotonic()
        if msg.get_type() == "MISSION_ACK":
            if msg.type == mavlink.MAV_MISSION_ACCEPTED and last_sent == count - 1:
                return time.monotonic() - t0
            if msg.type == mavlink.MAV_MISSION_DENIED and last_sent is None:
                # another client's upload is in progress: try again shortly
                time.sleep(retry_s)
                conn.mav.mission_count_send(conn.target_system, conn.target_component, count,
                                            mavlink.MAV_MISSION_TYPE_MISSION)
                continue
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                raise UploadFailed(f"upload NACK {msg.type} after item {last_sent}")
            continue
        if 0 <= msg.seq < count:
            conn.mav.send(item_message(conn, items[msg.seq]))
            last_sent = msg.seq
    raise UploadFailed(f"upload of {count} items timed out after {timeout_s} s (last sent {last_sent})")


def download(conn, *, retry_s: float = 0.3, timeout_s: float = 30.0) -> list[MissionItem]:
    """Download the mission (MISSION_REQUEST_LIST, MISSION_REQUEST_INT per item) with retries."""
    deadline = time.monotonic() + timeout_s
    count = None
    while count is None:
        if time.monotonic() > deadline:
            raise UploadFailed("no MISSION_COUNT")
        conn.mav.mission_request_list_send(conn.target_system, conn.target_component, mavlink.MAV_MISSION_TYPE_MISSION)
        msg = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=retry_s)
        if msg is not None and msg.get_srcSystem() == conn.target_system:
            count = msg.count
    items: list[MissionItem] = []
    for seq in range(count):
        while True:
            if time.monotonic() > deadline:
                raise UploadFailed(f"download timed out at item {seq} of {count}")
            conn.mav.mission_request_int_send(conn.target_system, conn.target_component, seq,
                                              mavlink.MAV_MISSION_TYPE_MISSION)
            msg = conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=retry_s)
            if msg is not None and msg.seq == seq:
                items.append(MissionItem(seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
                                         autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2,
                                         param3=msg.param3, param4=msg.param4, x=msg.x, y=msg.y, z=msg.z,
                                         mission_type=msg.mission_type))
                break
    conn.mav.mission_ack_send(conn.target_system, conn.target_component, mavlink.MAV_MISSION_ACCEPTED,
                              mavlink.MAV_MISSION_TYPE_MISSION)
    return items


def command_long(conn, command: int, *params: float, timeout_s: float = 3.0, retries: int = 3):
    """Send COMMAND_LONG (7 params, zero-padded) and return its COMMAND_ACK (None when none came)."""
    p = list(params) + [0.0] * (7 - len(params))
    for _ in range(retries):
        conn.mav.command_long_send(conn.target_system, conn.target_component, command, 0, *p)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout_s / retries,
                              condition=f"COMMAND_ACK.command=={command}")
        if ack is not None:
            return ack
    return None


def waypoint(seq: int, lat_deg: float, lon_deg: float, alt_m: float, radius_m: float = 50.0) -> MissionItem:
    """A NAV_WAYPOINT at an AMSL altitude (MAV_FRAME_GLOBAL_INT) with an acceptance radius."""
    return MissionItem(seq=seq, frame=mavlink.MAV_FRAME_GLOBAL_INT, command=mavlink.MAV_CMD_NAV_WAYPOINT,
                       autocontinue=1, param2=radius_m, x=round(lat_deg * 1e7), y=round(lon_deg * 1e7), z=alt_m)


def home_item(lat_deg: float, lon_deg: float, alt_m: float) -> MissionItem:
    """Item 0 as this vehicle (and ArduPilot) reads it back: home, MAV_FRAME_GLOBAL, NAV_WAYPOINT."""
    return MissionItem(seq=0, frame=mavlink.MAV_FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_WAYPOINT, autocontinue=1,
                       x=round(lat_deg * 1e7), y=round(lon_deg * 1e7), z=alt_m)


def same_items(a: list[MissionItem], b: list[MissionItem]) -> bool:
    """Item-by-item equality ignoring the `current` flag (the vehicle sets it on its current item)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        fx = (x.seq, x.frame, x.command, x.autocontinue, x.x, x.y, x.mission_type)
        fy = (y.seq, y.frame, y.command, y.autocontinue, y.x, y.y, y.mission_type)
        px = (x.param1, x.param2, x.param3, x.param4, x.z)
        py = (y.param1, y.param2, y.param3, y.param4, y.z)
        if fx != fy or any(not (p == q or (math.isnan(p) and math.isnan(q))) for p, q in zip(px, py)):
            return False
    return True
