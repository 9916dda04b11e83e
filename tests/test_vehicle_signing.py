"""`avops vehicle --signing-key`: a signed client commands it; unsigned and wrong-key clients change nothing."""

from __future__ import annotations

import json
import time

import mavlink_client as mc

mavlink = mc.mavlink
KEY = bytes(range(1, 33))
WRONG = bytes(32)


def _raw_conn(port: int, key: bytes | None):
    """A client that does not wait for a heartbeat (a wrong key rejects the vehicle's signed ones)."""
    conn = mc.mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                         source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    conn.target_system, conn.target_component = 1, 1
    return conn


def _attack(conn) -> None:
    """Everything that would change the vehicle: mode, arming, parameters, a mission upload, a clear."""
    for _ in range(3):
        conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                   11, 0, 0, 0, 0, 0)
        conn.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15)
        conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
        conn.mav.param_set_send(1, 1, b"WP_RADIUS", 5.0, mavlink.MAV_PARAM_TYPE_REAL32)
        conn.mav.mission_count_send(1, 1, 2)
        for seq in range(2):
            conn.mav.send(mc.item_message(conn, mc.waypoint(seq, 47.1, 8.1, 900.0)))
        conn.mav.mission_clear_all_send(1, 1)
        time.sleep(0.05)


def test_only_the_signed_client_changes_the_vehicle() -> None:
    """Commands and uploads from unsigned and wrong-key clients get no answer and leave mode, arming, params and
    mission as they were; the vehicle counts them; the signed client then changes all of them."""
    vehicle = mc.start_vehicle("--signing-key", KEY.hex(), "--state-json", alt=1000.0, speedup=5.0)
    try:
        good = mc.connect(vehicle.port, signing_key=KEY)
        items = [mc.home_item(47.0, 8.0, 1000.0), mc.waypoint(1, 47.02, 8.0, 1000.0), mc.waypoint(2, 47.02, 8.02, 1000.0)]
        mc.upload(good, items)
        for key in (None, WRONG):
            bad = _raw_conn(vehicle.port, key)
            _attack(bad)
            # no answer of any kind to the attacker's requests
            assert bad.recv_match(type=["COMMAND_ACK", "MISSION_ACK", "MISSION_REQUEST_INT", "PARAM_VALUE"],
                                  blocking=True, timeout=0.5) is None
            bad.close()
        hb = good.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0)
        assert hb.custom_mode == 12 and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # LOITER, armed
        assert mc.same_items(items, mc.download(good))
        good.mav.param_request_read_send(1, 1, b"WP_RADIUS", -1)
        assert good.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0).param_value == 90.0

        # the signed client's commands work
        ack = mc.command_long(good, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 11)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert good.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0, condition="HEARTBEAT.custom_mode==11")
        mc.upload(good, items[:2])
        assert len(mc.download(good)) == 2
        good.close()
    finally:
        vehicle.stop()
    state = json.loads(vehicle.final_stdout.strip().splitlines()[-1])
    assert state["link"]["signature_rejected"] >= 2 * 3 * 7  # every attack packet of both clients
