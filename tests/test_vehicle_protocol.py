"""`avops vehicle` answers the mission protocol, commands and parameters as ArduPlane does (plain pymavlink client)."""

from __future__ import annotations

import math
import time

import pytest

import mavlink_client as mc
from mission.items import float32

mavlink = mc.mavlink
HOME = (47.0, 8.0, 1000.0)


@pytest.fixture(scope="module")
def vehicle():
    v = mc.start_vehicle("--mission-timeout-s", "1.0", "--telemetry-hz", "5", alt=HOME[2], heading=0.0, speedup=10.0)
    yield v
    assert v.stop() == 0  # SIGTERM is a clean exit


@pytest.fixture
def conn(vehicle):
    c = mc.connect(vehicle.port)
    yield c
    c.close()


def _ack(conn, timeout_s: float = 2.0):
    return conn.recv_match(type="MISSION_ACK", blocking=True, timeout=timeout_s)


def _send_item(conn, item) -> None:
    conn.mav.send(mc.item_message(conn, item))


def test_count_65535_is_no_space_and_count_0_clears(conn) -> None:
    """MISSION_COUNT above what the vehicle holds is NO_SPACE; a count of 0 is a clear (home only)."""
    conn.mav.mission_count_send(conn.target_system, conn.target_component, 65535)
    assert _ack(conn).type == mavlink.MAV_MISSION_NO_SPACE
    conn.mav.mission_count_send(conn.target_system, conn.target_component, 0)
    assert _ack(conn).type == mavlink.MAV_MISSION_ACCEPTED
    assert [i.seq for i in mc.download(conn)] == [0]


@pytest.mark.parametrize(
    ("change", "code"),
    [
        (dict(command=mavlink.MAV_CMD_NAV_LAND), mavlink.MAV_MISSION_UNSUPPORTED),
        (dict(frame=mavlink.MAV_FRAME_LOCAL_NED), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
        (dict(x=950_000_000), mavlink.MAV_MISSION_INVALID_PARAM5_X),
        (dict(y=-1_900_000_000), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (dict(param1=float("inf")), mavlink.MAV_MISSION_INVALID_PARAM1),
    ],
)
def test_bad_items_are_nacked_and_the_old_mission_stays(conn, change, code) -> None:
    """An unflyable item ends the upload with its MAV_MISSION_RESULT code; the stored mission is unchanged."""
    good = [mc.home_item(*HOME), mc.waypoint(1, 47.01, 8.0, 1000.0)]
    mc.upload(conn, good)
    fields = {**mc.waypoint(1, 47.02, 8.0, 1000.0).to_dict(), **change}  # raw: MissionItem refuses inf
    conn.mav.mission_count_send(conn.target_system, conn.target_component, 2)
    for _ in range(2):
        req = conn.recv_match(type="MISSION_REQUEST_INT", blocking=True, timeout=2.0)
        assert req is not None
        if req.seq == 0:
            _send_item(conn, good[0])
        else:
            f = fields
            conn.mav.mission_item_int_send(conn.target_system, conn.target_component, 1, f["frame"], f["command"], 0, 1,
                                           f["param1"], f["param2"], f["param3"], f["param4"], f["x"], f["y"], f["z"])
        if req.seq == 1:
            break
    assert _ack(conn).type == code
    assert mc.same_items(good, mc.download(conn))


def test_missing_items_are_re_requested_then_the_upload_times_out(conn) -> None:
    """Without an answer the vehicle re-sends MISSION_REQUEST_INT for the same item, then cancels the upload."""
    conn.mav.mission_count_send(conn.target_system, conn.target_component, 3)
    seqs = []
    t0 = time.monotonic()
    while True:
        msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=3.0)
        assert msg is not None
        if msg.get_type() == "MISSION_ACK":
            break
        seqs.append(msg.seq)
    assert msg.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert len(seqs) >= 3 and set(seqs) == {0}
    assert time.monotonic() - t0 < 3.0


def test_float_mission_items_are_accepted_and_read_back_in_both_forms(conn) -> None:
    """MISSION_ITEM (float degrees) uploads; MISSION_REQUEST answers MISSION_ITEM, MISSION_REQUEST_INT the int form."""
    conn.mav.mission_count_send(conn.target_system, conn.target_component, 2)
    for _ in range(2):
        req = conn.recv_match(type="MISSION_REQUEST_INT", blocking=True, timeout=2.0)
        lat = 47.0 if req.seq == 0 else 47.0123456
        conn.mav.mission_item_send(conn.target_system, conn.target_component, req.seq,
                                   mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
                                   0, 30.0, 0, 0, lat, 8.0, 100.0)
    assert _ack(conn).type == mavlink.MAV_MISSION_ACCEPTED
    conn.mav.mission_request_send(conn.target_system, conn.target_component, 1)
    item = conn.recv_match(type="MISSION_ITEM", blocking=True, timeout=2.0)
    assert item is not None and abs(item.x - 47.0123456) < 5e-6 and item.z == 100.0  # float32 degrees
    back = mc.download(conn)
    assert back[1].x == round(float32(47.0123456) * 1e7) and back[1].frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert back[0].x == round(HOME[0] * 1e7) and back[0].z == HOME[2]  # item 0 reads back as home
    conn.mav.mission_request_int_send(conn.target_system, conn.target_component, 9)
    assert _ack(conn).type == mavlink.MAV_MISSION_INVALID_SEQUENCE


def test_fence_and_rally_lists_are_empty(conn) -> None:
    """Fence/rally: the list is empty, an empty upload is accepted, a non-empty one UNSUPPORTED."""
    conn.mav.mission_request_list_send(conn.target_system, conn.target_component, mavlink.MAV_MISSION_TYPE_FENCE)
    msg = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=2.0)
    assert (msg.count, msg.mission_type) == (0, mavlink.MAV_MISSION_TYPE_FENCE)
    conn.mav.mission_count_send(conn.target_system, conn.target_component, 4, mavlink.MAV_MISSION_TYPE_RALLY)
    ack = _ack(conn)
    assert (ack.type, ack.mission_type) == (mavlink.MAV_MISSION_UNSUPPORTED, mavlink.MAV_MISSION_TYPE_RALLY)


def test_items_for_another_system_are_ignored(conn) -> None:
    """A MISSION_COUNT addressed to system 42 gets no answer from system 1."""
    conn.mav.mission_count_send(42, 1, 3)
    assert conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=0.5) is None


def test_clear_all_and_set_current(conn) -> None:
    """MISSION_SET_CURRENT moves MISSION_CURRENT; MISSION_CLEAR_ALL leaves only home."""
    items = [mc.home_item(*HOME)] + [mc.waypoint(i, 47.0 + 0.01 * i, 8.0, 1000.0) for i in range(1, 4)]
    mc.upload(conn, items)
    conn.mav.mission_set_current_send(conn.target_system, conn.target_component, 2)
    cur = conn.recv_match(type="MISSION_CURRENT", blocking=True, timeout=2.0, condition="MISSION_CURRENT.seq==2")
    assert cur is not None and cur.total == 3
    conn.mav.mission_clear_all_send(conn.target_system, conn.target_component)
    assert _ack(conn).type == mavlink.MAV_MISSION_ACCEPTED
    assert len(mc.download(conn)) == 1


def test_modes_arming_and_unknown_commands(conn) -> None:
    """DO_SET_MODE / SET_MODE switch ArduPlane modes (seen in HEARTBEAT); disarm in flight needs the force code."""
    ack = mc.command_long(conn, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 11)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0, condition="HEARTBEAT.custom_mode==11")
    assert hb is not None and hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.type == mavlink.MAV_TYPE_FIXED_WING and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    conn.mav.set_mode_send(conn.target_system, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 12)
    ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0, condition="COMMAND_ACK.command==11")
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert mc.command_long(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, 77).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert mc.command_long(conn, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink.MAV_RESULT_DENIED
    assert mc.command_long(conn, mavlink.MAV_CMD_DO_DIGICAM_CONTROL).result == mavlink.MAV_RESULT_UNSUPPORTED
    conn.mav.mission_clear_all_send(conn.target_system, conn.target_component)
    _ack(conn)
    assert mc.command_long(conn, mavlink.MAV_CMD_MISSION_START, 0, 0).result == mavlink.MAV_RESULT_FAILED


def test_reposition_goes_guided_and_change_speed_takes_hold(conn) -> None:
    """DO_REPOSITION (COMMAND_INT) switches to GUIDED toward the point; DO_CHANGE_SPEED sets the airspeed."""
    conn.mav.command_int_send(conn.target_system, conn.target_component, mavlink.MAV_FRAME_GLOBAL_INT,
                              mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
                              0, 0, 470200000, 80000000, 1100.0)
    ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0, condition="COMMAND_ACK.command==192")
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0, condition="HEARTBEAT.custom_mode==15")
    assert mc.command_long(conn, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 44.0, -1).result == mavlink.MAV_RESULT_ACCEPTED
    conn.mav.param_request_read_send(conn.target_system, conn.target_component, b"AIRSPEED_CRUISE", -1)
    assert conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0) is not None
    deadline = time.monotonic() + 8.0
    hud = None
    while time.monotonic() < deadline:
        hud = conn.recv_match(type="VFR_HUD", blocking=True, timeout=1.0)
        if hud is not None and abs(hud.airspeed - 44.0) < 1.0:
            break
    assert hud is not None and abs(hud.airspeed - 44.0) < 1.0
    mc.command_long(conn, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 51.4, -1)


@pytest.mark.parametrize(("param4", "turn"), [(0.0, 1.0), (math.nan, 1.0), (1.0, -1.0)])
def test_reposition_loiters_the_way_param4_says(param4: float, turn: float) -> None:
    """As ArduPlane 4.x: DO_REPOSITION's param3 > 0 is the loiter radius and its param4 (yaw) other than 0 or NaN
    loiters counter-clockwise, else clockwise (the executive holds an aircraft circling away from its target)."""
    from dynamics.geodesy import direct_deg

    vehicle = mc.start_vehicle(alt=HOME[2], heading=0.0, speedup=50.0)
    try:
        c = mc.connect(vehicle.port)
        lat, lon, _ = direct_deg(HOME[0], HOME[1], 0.0, 600.0)
        c.mav.command_int_send(c.target_system, c.target_component, mavlink.MAV_FRAME_GLOBAL_INT,
                               mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
                               400.0, param4, round(lat * 1e7), round(lon * 1e7), HOME[2])
        ack = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0, condition="COMMAND_ACK.command==192")
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        rates = []
        deadline = time.monotonic() + 6.0  # 300 s simulated: out to the circle, then round it
        while time.monotonic() < deadline:
            att = c.recv_match(type="ATTITUDE", blocking=True, timeout=1.0)
            if att is not None and att.time_boot_ms > 90_000:  # on the circle by then (600 m, then 400 m out)
                rates.append(att.yawspeed)
        assert len(rates) > 20 and turn * sum(rates) / len(rates) > 0.05  # rad/s: a c172p's 400 m circle is 0.13
    finally:
        vehicle.stop()


def test_params_list_read_set(conn) -> None:
    """PARAM_REQUEST_LIST lists every parameter; PARAM_SET changes a writable one and answers its value."""
    conn.mav.param_request_list_send(conn.target_system, conn.target_component)
    names = {}
    while True:
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if msg is None:
            break
        names[msg.param_id] = msg.param_value
        if len(names) == msg.param_count:
            break
    assert {"WP_RADIUS", "WP_LOITER_RAD", "AIRSPEED_CRUISE", "SYSID_THISMAV", "ALT_HOLD_RTL"} <= set(names)
    assert names["SYSID_THISMAV"] == 1 and names["WP_LOITER_RAD"] == 700.0  # c172p's loiter radius
    conn.mav.param_set_send(conn.target_system, conn.target_component, b"WP_RADIUS", 35.0,
                            mavlink.MAV_PARAM_TYPE_REAL32)
    msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
    assert (msg.param_id, msg.param_value) == ("WP_RADIUS", 35.0)
    conn.mav.param_set_send(conn.target_system, conn.target_component, b"SYSID_THISMAV", 9.0,
                            mavlink.MAV_PARAM_TYPE_REAL32)
    msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
    assert (msg.param_id, msg.param_value) == ("SYSID_THISMAV", 1.0)  # read-only: the value in force


def test_autopilot_version_home_and_message_intervals(conn) -> None:
    """REQUEST_MESSAGE gives AUTOPILOT_VERSION with MISSION_INT; SET_MESSAGE_INTERVAL sets a rate in simulated time."""
    ack = mc.command_long(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    ver = conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=2.0)
    assert ver.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert ver.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    mc.command_long(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    home = conn.recv_match(type="HOME_POSITION", blocking=True, timeout=2.0)
    assert (home.latitude, home.longitude, home.altitude) == (470000000, 80000000, 1000000)
    # 2 Hz of simulated time for ATTITUDE; the default rates: >= 4 Hz (here 5) for the fast streams, 1 Hz heartbeat
    ack = mc.command_long(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 500_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    stamps: dict[str, list[int]] = {"ATTITUDE": [], "GLOBAL_POSITION_INT": [], "HEARTBEAT": []}
    last_t = 0
    deadline = time.monotonic() + 3.0  # 30 s of simulated time at x10
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=list(stamps) + ["SYSTEM_TIME"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "SYSTEM_TIME":
            last_t = msg.time_boot_ms
        elif msg.get_type() == "HEARTBEAT":
            if last_t:  # stamped by the SYSTEM_TIME (1 Hz) before it
                stamps["HEARTBEAT"].append(last_t)
        else:
            stamps[msg.get_type()].append(msg.time_boot_ms)

    def rate(ts: list[int]) -> float:
        return (len(ts) - 1) / ((ts[-1] - ts[0]) / 1000.0)

    assert abs(rate(stamps["ATTITUDE"]) - 2.0) < 0.2
    assert rate(stamps["GLOBAL_POSITION_INT"]) >= 4.0
    assert len(stamps["HEARTBEAT"]) >= 20 and 0.8 < rate(stamps["HEARTBEAT"]) < 1.25
    mc.command_long(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0)
