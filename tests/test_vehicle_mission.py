"""`avops vehicle` flies an uploaded mission: items reached in order, inside their radius, in the flight-time model's time."""

from __future__ import annotations

import math
import time

import pytest

import mavlink_client as mc
from dynamics.aircraft import get_aircraft
from dynamics.flight_time import Leg, Task, leg_performance, simulate_leg_time
from dynamics.geodesy import GeoPoint, direct_deg, flat_distance_m

mavlink = mc.mavlink
LAT0, LON0 = 47.0, 8.0


@pytest.mark.slow
def test_ten_item_mission_round_trips_and_flies_in_order_in_simulated_leg_times() -> None:
    """Upload 10 items, download them identical, start: every waypoint reached in order within its acceptance
    radius, each leg within 2% of dynamics.flight_time.simulate_leg_time for the same leg."""
    ac = get_aircraft("c172p")
    alt = ac.cruise_alt_m
    radius = 25.0
    vehicle = mc.start_vehicle(alt=alt, heading=90.0, speedup=50.0)
    try:
        conn = mc.connect(vehicle.port)
        items = [mc.home_item(LAT0, LON0, alt)]
        lat, lon, hdg = LAT0, LON0, 90.0
        turns = (0, 60, -45, 90, -120, 30, -60, 100, -90, 45)  # degrees at each waypoint, both ways
        for seq in range(1, 11):
            hdg = (hdg + turns[seq - 1]) % 360.0
            lat, lon, _ = direct_deg(lat, lon, hdg, 4000.0)
            items.append(mc.waypoint(seq, lat, lon, alt, radius_m=radius))
        mc.upload(conn, items)
        back = mc.download(conn)
        assert mc.same_items(items, back)
        ack = mc.command_long(conn, mavlink.MAV_CMD_MISSION_START, 0, 0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED

        reached: list[tuple[int, float, float, float, float]] = []  # seq, time_s, lat, lon, heading
        position = None
        deadline = time.monotonic() + 60.0
        while len(reached) < 10 and time.monotonic() < deadline:
            msg = conn.recv_match(type=["MISSION_ITEM_REACHED", "GLOBAL_POSITION_INT"], blocking=True, timeout=1.0)
            if msg is None:
                continue
            if msg.get_type() == "GLOBAL_POSITION_INT":
                position = msg
            else:
                # the vehicle sends GLOBAL_POSITION_INT right before MISSION_ITEM_REACHED
                assert position is not None
                reached.append((msg.seq, position.time_boot_ms / 1000.0, position.lat / 1e7, position.lon / 1e7,
                                position.hdg / 100.0))
        assert [r[0] for r in reached] == list(range(1, 11))
        for seq, _, lat_r, lon_r, _ in reached:
            it = items[seq]
            assert flat_distance_m(lat_r, lon_r, it.x / 1e7, it.y / 1e7) <= radius + 1.0  # 1e-7 deg telemetry
        for (s0, t0, _, _, h0), (s1, t1, _, _, _) in zip(reached, reached[1:]):
            a, b = items[s0], items[s1]
            sim = simulate_leg_time(Leg("c172p", GeoPoint(a.x / 1e7, a.y / 1e7, alt), h0,
                                        GeoPoint(b.x / 1e7, b.y / 1e7, alt), Task.CLASSIFY), leg_performance("c172p"))
            assert abs((t1 - t0) - sim.time_s) <= 0.02 * sim.time_s, (s1, t1 - t0, sim.time_s)
    finally:
        vehicle.stop()


def _mission_with_every_item(alt: float) -> list:
    """Home, waypoint, speed change, one loiter turn, a jump back once, a timed loiter, termination."""
    lat1, lon1, _ = direct_deg(LAT0, LON0, 90.0, 1500.0)
    lat2, lon2, _ = direct_deg(lat1, lon1, 0.0, 2500.0)
    lat3, lon3, _ = direct_deg(lat2, lon2, 90.0, 2500.0)
    e7 = lambda d: round(d * 1e7)  # noqa: E731
    M = mc.MissionItem
    return [
        mc.home_item(LAT0, LON0, alt),
        mc.waypoint(1, lat1, lon1, alt, radius_m=60.0),
        M(seq=2, frame=mavlink.MAV_FRAME_MISSION, command=mavlink.MAV_CMD_DO_CHANGE_SPEED, param1=0, param2=45.0,
          param3=-1),
        M(seq=3, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=mavlink.MAV_CMD_NAV_LOITER_TURNS,
          param1=1.0, param3=700.0, x=e7(lat2), y=e7(lon2), z=0.0),
        M(seq=4, frame=mavlink.MAV_FRAME_MISSION, command=mavlink.MAV_CMD_DO_JUMP, param1=1, param2=1),
        M(seq=5, frame=mavlink.MAV_FRAME_GLOBAL_INT, command=mavlink.MAV_CMD_NAV_LOITER_TIME, param1=30.0,
          param3=-700.0, x=e7(lat3), y=e7(lon3), z=alt),
        M(seq=6, frame=mavlink.MAV_FRAME_MISSION, command=mavlink.MAV_CMD_DO_FLIGHTTERMINATION, param1=1.0),
    ]


@pytest.mark.slow
def test_every_item_type_runs_and_termination_expends_the_vehicle() -> None:
    """Waypoint, DO_CHANGE_SPEED, LOITER_TURNS, DO_JUMP (once), LOITER_TIME, DO_FLIGHTTERMINATION run in order;
    the terminated vehicle says MAV_STATE_FLIGHT_TERMINATION and refuses commands."""
    alt = 1000.0
    vehicle = mc.start_vehicle(alt=alt, heading=90.0, speedup=60.0)
    try:
        conn = mc.connect(vehicle.port)
        items = _mission_with_every_item(alt)
        mc.upload(conn, items)
        assert mc.same_items(items, mc.download(conn))
        ack = mc.command_long(conn, mavlink.MAV_CMD_MISSION_START, 1, 0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        reached: list[int] = []
        speeds: list[float] = []
        texts: list[str] = []
        terminated = None
        reached_t: list[float] = []
        now_s = 0.0
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            msg = conn.recv_match(type=["MISSION_ITEM_REACHED", "HEARTBEAT", "VFR_HUD", "STATUSTEXT",
                                        "GLOBAL_POSITION_INT"], blocking=True, timeout=1.0)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "GLOBAL_POSITION_INT":
                now_s = msg.time_boot_ms / 1000.0
            elif kind == "MISSION_ITEM_REACHED":
                reached.append(msg.seq)
                reached_t.append(now_s)
            elif kind == "VFR_HUD" and reached and reached[-1] == 2:
                speeds.append(msg.airspeed)
            elif kind == "STATUSTEXT":
                texts.append(msg.text)
            elif kind == "HEARTBEAT" and msg.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION:
                terminated = msg
                break
        assert reached == [1, 2, 3, 1, 2, 3, 5, 6]
        # one captured turn of a 700 m circle takes ~86 s; the timed loiter at least its 30 s after capture
        assert reached_t[2] - reached_t[1] > 80.0
        assert reached_t[6] - reached_t[5] > 30.0
        assert terminated is not None and not terminated.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert any("terminated" in t for t in texts)
        assert speeds and abs(speeds[-1] - 45.0) < 2.0  # DO_CHANGE_SPEED took hold
        ack = mc.command_long(conn, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 12)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        conn.mav.mission_count_send(conn.target_system, conn.target_component, 3)
        nack = conn.recv_match(type="MISSION_ACK", blocking=True, timeout=2.0)
        assert nack is not None and nack.type == mavlink.MAV_MISSION_DENIED
    finally:
        vehicle.stop()


@pytest.mark.slow
def test_a_waypoint_inside_the_turn_circle_is_reached_by_a_teardrop() -> None:
    """A c172p heading east with its next waypoint 250 m to its left (inside the ~470 m circle a left turn
    at 30° bank flies): it goes straight on until the point is outside that circle, then turns back and
    reaches it within its acceptance radius in about a teardrop's time (< 75 s), instead of orbiting it."""
    ac = get_aircraft("c172p")
    alt = ac.cruise_alt_m
    vehicle = mc.start_vehicle(alt=alt, heading=90.0, speedup=50.0)
    try:
        conn = mc.connect(vehicle.port)
        lat, lon, _ = direct_deg(LAT0, LON0, 0.0, 250.0)
        mc.upload(conn, [mc.home_item(LAT0, LON0, alt), mc.waypoint(1, lat, lon, alt, radius_m=50.0)])
        start = None
        while start is None:
            msg = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=5.0)
            assert msg is not None
            start = msg.time_boot_ms / 1000.0
        ack = mc.command_long(conn, mavlink.MAV_CMD_MISSION_START, 0, 0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        position = reached = None
        deadline = time.monotonic() + 10.0
        while reached is None and time.monotonic() < deadline:
            msg = conn.recv_match(type=["MISSION_ITEM_REACHED", "GLOBAL_POSITION_INT"], blocking=True, timeout=1.0)
            if msg is not None and msg.get_type() == "GLOBAL_POSITION_INT":
                position = msg
            elif msg is not None:
                reached = position
        assert reached is not None, "waypoint 1 not reached within 10 s of wall time (500 s simulated)"
        assert reached.time_boot_ms / 1000.0 - start < 75.0
        assert flat_distance_m(reached.lat / 1e7, reached.lon / 1e7, lat, lon) <= 51.0
    finally:
        vehicle.stop()


def _positions_when_reached(conn, last_seq: int, wall_s: float = 20.0) -> dict:
    """Each item's GLOBAL_POSITION_INT when it was reached (the vehicle sends one just before its
    MISSION_ITEM_REACHED, at the same time), until `last_seq` is, for at most `wall_s` of wall time."""
    position, reached = None, {}
    deadline = time.monotonic() + wall_s
    while last_seq not in reached and time.monotonic() < deadline:
        msg = conn.recv_match(type=["MISSION_ITEM_REACHED", "GLOBAL_POSITION_INT"], blocking=True, timeout=1.0)
        if msg is not None and msg.get_type() == "GLOBAL_POSITION_INT":
            position = msg
        elif msg is not None:
            reached[msg.seq] = position
    assert last_seq in reached, f"waypoint {last_seq} not reached within {wall_s:.0f} s of wall time"
    return reached


@pytest.mark.parametrize(("distance_m", "relative_deg", "wind_from_deg"), [(985.0, -99.0, 146.0), (784.0, 41.0, 76.0), (1120.0, -119.0, 176.0), (1018.0, 105.0, 3.0), (700.0, 60.0, 90.0), (700.0, -60.0, 270.0), (600.0, 90.0, 0.0), (900.0, 120.0, 180.0)])
def test_a_waypoint_far_off_the_nose_is_reached_in_the_models_time(distance_m: float, relative_deg: float,
                                                                   wind_from_deg: float) -> None:
    """A c172p in a 12 m/s wind, after a 4 km run-in due north, with its next waypoint 1.6-2.9 turn radii away
    and 41-99° off the run-in: it turns the way the model's minimum-time path does
    (`task_geometry.approach_turn`) and reaches the point within 5 % of the model's time from where it
    accepted the run-in point. (Turning the short way, it met such points inside its circle and flew 49-155 %
    longer.)"""
    from dynamics import dubins
    from dynamics.geodesy import LocalFrame
    from dynamics.task_geometry import reach

    alt = get_aircraft("c172p").cruise_alt_m
    vehicle = mc.start_vehicle("--aircraft", "c172p", "--wind-speed-m-s", "12", "--wind-from-deg", str(wind_from_deg),
                               alt=alt, heading=0.0, speedup=50.0)
    try:
        conn = mc.connect(vehicle.port)
        run_in = direct_deg(LAT0, LON0, 0.0, 4000.0)
        lat, lon, _ = direct_deg(run_in[0], run_in[1], relative_deg % 360.0, distance_m)
        mc.upload(conn, [mc.home_item(LAT0, LON0, alt), mc.waypoint(1, run_in[0], run_in[1], alt, radius_m=50.0),
                         mc.waypoint(2, lat, lon, alt, radius_m=50.0)])
        ack = mc.command_long(conn, mavlink.MAV_CMD_MISSION_START, 0, 0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        reached = _positions_when_reached(conn, 2)
        first, last = reached[1], reached[2]
        flown_s = (last.time_boot_ms - first.time_boot_ms) / 1000.0
        e, n = LocalFrame(GeoPoint(lat, lon, alt)).to_enu_deg(first.lat / 1e7, first.lon / 1e7)
        model_s, _, _ = reach(dubins.Pose(e, n, first.hdg / 100.0), 0.0, 0.0, leg_performance("c172p"),
                              *dubins.wind_vector_m_s(12.0, wind_from_deg))
        assert abs(flown_s - model_s) <= 0.05 * model_s, (flown_s, model_s)
    finally:
        vehicle.stop()


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_point_at_the_end_of_a_turn_is_met_by_an_aircraft_still_faster_than_planned(seed: int) -> None:
    """A T-6 in moderate turbulence, 10 % faster than cruise on its run-in and slowed to cruise at the run-in
    point (DO_CHANGE_SPEED), whose next waypoint lies 2 % outside its cruise turn circle, 130° round it: the
    model's path is that turn with nothing to spare. Still fast (it slows down slower than it turns), the
    aircraft turns wider; at its bank limit it passed the point and looped (seed 1: 103 s for the model's 27).
    With the approach's bank reserve (`vehicle.BANK_RESERVE_DEG`) it meets the point in the model's time from
    the run-in point, less what the extra speed saves (at most 10 %), never more than 5 % longer."""
    from dynamics import dubins
    from dynamics.geodesy import LocalFrame
    from dynamics.task_geometry import reach
    from mission.items import MissionItem

    perf = leg_performance("t6texan2", "moderate")
    alt = get_aircraft("t6texan2").cruise_alt_m
    vehicle = mc.start_vehicle("--aircraft", "t6texan2", "--turbulence", "moderate", "--seed", str(seed),
                               "--airspeed-m-s", str(round(1.1 * perf.tas_m_s, 1)), alt=alt, heading=0.0, speedup=50.0)
    try:
        conn = mc.connect(vehicle.port)
        run_in = direct_deg(LAT0, LON0, 0.0, 4000.0)
        # the left turn circle after the roll-in lag, from the run-in point northbound; the point 130° round it
        r = 1.02 * perf.turn_radius_m
        lag_m = perf.turn_entry_lag_s * perf.tas_m_s
        e, n = -r + r * math.cos(math.radians(130.0)), lag_m + r * math.sin(math.radians(130.0))
        point = LocalFrame(GeoPoint(run_in[0], run_in[1], alt)).from_enu(e, n)
        slow = MissionItem(seq=2, frame=mavlink.MAV_FRAME_MISSION, command=mavlink.MAV_CMD_DO_CHANGE_SPEED,
                           param2=perf.tas_m_s, param3=-1.0)
        mc.upload(conn, [mc.home_item(LAT0, LON0, alt), mc.waypoint(1, run_in[0], run_in[1], alt, radius_m=50.0), slow,
                         mc.waypoint(3, point.lat_deg, point.lon_deg, alt, radius_m=50.0)])
        ack = mc.command_long(conn, mavlink.MAV_CMD_MISSION_START, 0, 0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        reached = _positions_when_reached(conn, 3)
        first, last = reached[1], reached[3]
        flown_s = (last.time_boot_ms - first.time_boot_ms) / 1000.0
        e0, n0 = LocalFrame(GeoPoint(point.lat_deg, point.lon_deg, alt)).to_enu_deg(first.lat / 1e7, first.lon / 1e7)
        model_s, _, approach = reach(dubins.Pose(e0, n0, first.hdg / 100.0), 0.0, 0.0, perf, 0.0, 0.0)
        assert approach.path.air_path.turn_angles_deg[0] < 180.0  # at cruise the model turns toward it: no loop
        assert 0.9 * model_s <= flown_s <= 1.05 * model_s, (flown_s, model_s)
    finally:
        vehicle.stop()


def test_an_aircraft_paced_to_its_floor_keeps_its_cruise_turn() -> None:
    """A T-6 told to fly its pacing floor (63 m/s against its 90 m/s cruise), whose next waypoint lies 30° right
    of its nose 700 m out: inside its cruise turn circle (~1 km), outside the one its bank limit flies at 63 m/s
    (~0.5 km). Pacing changes how fast the path is flown, not the path (`LegPerformance.paced`): the model times
    it the long way round at the cruise radius, and the aircraft, banking less, flies that in the model's time
    (within 5 %). At its bank limit it turned the short way, in half that: seed 106's T-6 came 50 s early to an
    attack its plan timed the long way, was held, and looped twice."""
    from dynamics import dubins
    from dynamics.geodesy import LocalFrame
    from dynamics.task_geometry import reach
    from mission.run_shaping import pacing_floor_m_s

    perf = leg_performance("t6texan2")
    floor = pacing_floor_m_s("t6texan2")
    alt = get_aircraft("t6texan2").cruise_alt_m
    vehicle = mc.start_vehicle("--aircraft", "t6texan2", "--airspeed-m-s", str(floor), alt=alt, heading=0.0, speedup=50.0)
    try:
        conn = mc.connect(vehicle.port)
        run_in = direct_deg(LAT0, LON0, 0.0, 3000.0)
        point = direct_deg(run_in[0], run_in[1], 30.0, 700.0)
        mc.upload(conn, [mc.home_item(LAT0, LON0, alt), mc.waypoint(1, run_in[0], run_in[1], alt, radius_m=50.0),
                         mc.waypoint(2, point[0], point[1], alt, radius_m=50.0)])
        ack = mc.command_long(conn, mavlink.MAV_CMD_MISSION_START, 0, 0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        reached = _positions_when_reached(conn, 2)
        first, last = reached[1], reached[2]
        flown_s = (last.time_boot_ms - first.time_boot_ms) / 1000.0
        e0, n0 = LocalFrame(GeoPoint(point[0], point[1], alt)).to_enu_deg(first.lat / 1e7, first.lon / 1e7)
        pose = dubins.Pose(e0, n0, first.hdg / 100.0)
        model_s, _, approach = reach(pose, 0.0, 0.0, perf.paced(floor), 0.0, 0.0)
        short_s, _, _ = reach(pose, 0.0, 0.0, perf.at_airspeed(floor), 0.0, 0.0)
        assert approach.path.air_path.turn_angles_deg[0] > 180.0  # the long way round at the cruise radius
        assert model_s > 2.0 * short_s
        assert 0.95 * model_s <= flown_s <= 1.05 * model_s, (flown_s, model_s, short_s)
    finally:
        vehicle.stop()
