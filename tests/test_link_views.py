"""The typed views of the MAVLink messages avops reads (mission.link.VIEWS): exact values decoded from the wire."""

from __future__ import annotations

import math
import struct

from mission import link


def _wire(name: str, src: tuple[int, int] = (7, 1), **fields: object) -> object:
    """`name` built, encoded as MAVLink 2 and decoded again, as a link delivers it."""
    (msg,) = link.decode_packets(link.Encoder(*src).encode(link.message(name, **fields)))
    return msg


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def test_every_view_is_of_a_message_the_dialect_has() -> None:
    assert sorted(set(link.VIEWS) - set(link.message_names())) == []
    assert link.view_of(_wire("SYS_STATUS")) is None  # a message avops does not read has no view


def test_telemetry_views_convert_the_wire_units_once() -> None:
    """GLOBAL_POSITION_INT's 1e-7 degree, mm and cm/s; an unknown heading (65535) is None; HEARTBEAT's ids and
    armed flag; ATTITUDE's radians; STATUSTEXT without its NUL padding; HOME_POSITION's mm."""
    pos = link.view_of(_wire("GLOBAL_POSITION_INT", time_boot_ms=12345, lat=473977420, lon=85455940, alt=612500,
                             relative_alt=112500, vx=-250, vy=1000, vz=-320, hdg=9050))
    assert pos == link.PositionView(12345, 47.397742, 8.545594, 612.5, 112.5, 90.5, -2.5, 10.0, -3.2)
    assert link.view_of(_wire("GLOBAL_POSITION_INT", hdg=65535)).heading_deg is None
    hb = link.view_of(_wire("HEARTBEAT", src=(3, 1), type=link.MAV_TYPE_FIXED_WING, autopilot=link.MAV_AUTOPILOT_ARDUPILOTMEGA,
                            base_mode=link.MAV_MODE_FLAG_SAFETY_ARMED | link.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            custom_mode=10, system_status=link.MAV_STATE_ACTIVE))
    assert hb == link.HeartbeatView(3, 1, link.MAV_TYPE_FIXED_WING, link.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                    link.MAV_MODE_FLAG_SAFETY_ARMED | link.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10,
                                    link.MAV_STATE_ACTIVE) and hb.armed
    assert not link.view_of(_wire("HEARTBEAT", base_mode=link.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)).armed
    assert link.view_of(_wire("ATTITUDE", time_boot_ms=5, roll=0.5)) == link.AttitudeView(5, 0.5)
    assert link.view_of(_wire("STATUSTEXT", text=b"Mission: 3 WP")) == link.TextView("Mission: 3 WP")
    assert link.view_of(_wire("HOME_POSITION", latitude=-353632000, longitude=1491652000, altitude=584250)) == \
        link.HomeView(-35.3632, 149.1652, 584.25)
    assert link.view_of(_wire("VFR_HUD", airspeed=22.5, groundspeed=18.25)) == link.AirDataView(22.5, 18.25)
    assert link.view_of(_wire("MISSION_CURRENT", seq=4)) == link.MissionSeqView(4, False)
    assert link.view_of(_wire("MISSION_ITEM_REACHED", seq=4)) == link.MissionSeqView(4, True)


def test_mission_item_views_give_1e7_degree_positions_either_way() -> None:
    """MISSION_ITEM_INT's integers as they are; MISSION_ITEM's float32 degrees scaled by 1e7, not rounded (a
    receiver checks them), NaN kept."""
    common = dict(seq=2, frame=6, command=16, current=1, autocontinue=1, param1=0.0, param2=40.0, param3=0.0,
                  param4=float("nan"), z=150.0, mission_type=0)
    as_int = link.view_of(_wire("MISSION_ITEM_INT", x=-353632000, y=1491652000, **common))
    assert (as_int.x_e7, as_int.y_e7, as_int.seq, as_int.frame, as_int.command, as_int.z) == (-353632000.0, 1491652000.0, 2, 6, 16, 150.0)
    assert as_int.params[:3] == (0.0, 40.0, 0.0) and math.isnan(as_int.params[3])
    as_float = link.view_of(_wire("MISSION_ITEM", x=-35.3632, y=float("nan"), **common))
    assert as_float.x_e7 == _f32(-35.3632) * 1e7 and math.isnan(as_float.y_e7)


def test_protocol_answers_and_requests() -> None:
    """PARAM_* names cut at their NUL; the mission transfer's counts, requests (int or float items), acks and lists."""
    assert link.view_of(_wire("PARAM_VALUE", param_id=b"AIRSPEED_CRUISE", param_value=22.0, param_index=3, param_count=9)) == \
        link.ParamView("AIRSPEED_CRUISE", 22.0, 3, 9)
    assert link.view_of(_wire("PARAM_SET", param_id=b"TRIM_ARSPD_CM\x00xx", param_value=2200.0)) == \
        link.ParamSetView("TRIM_ARSPD_CM", 2200.0)
    assert link.view_of(_wire("PARAM_REQUEST_READ", param_id=b"", param_index=5)) == link.ParamReadView("", 5)
    assert link.view_of(_wire("SET_MODE", base_mode=1, custom_mode=10)) == link.SetModeView(1, 10)
    assert link.view_of(_wire("MISSION_COUNT", count=12, mission_type=1)) == link.MissionCountView(12, 1)
    assert link.view_of(_wire("MISSION_REQUEST_INT", seq=3)) == link.MissionRequestView(3, 0, True)
    assert link.view_of(_wire("MISSION_REQUEST", seq=3)) == link.MissionRequestView(3, 0, False)
    assert link.view_of(_wire("MISSION_ACK", type=link.MAV_MISSION_NO_SPACE)) == link.MissionAckView(link.MAV_MISSION_NO_SPACE, 0)
    assert link.view_of(_wire("MISSION_CLEAR_ALL", mission_type=link.MAV_MISSION_TYPE_ALL)) == \
        link.MissionListView(link.MAV_MISSION_TYPE_ALL)
    assert link.view_of(_wire("MISSION_SET_CURRENT", seq=7)) == link.MissionSeqView(7, False)
    assert link.view_of(_wire("COMMAND_ACK", command=176, result=link.MAV_RESULT_DENIED)) == \
        link.CommandAckView(176, link.MAV_RESULT_DENIED)
