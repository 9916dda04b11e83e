"""Pins plan → mission items (layout, altitudes, frames, flavors) and the read-back comparison as ArduPilot stores items."""

from __future__ import annotations

import math

import pytest

from dynamics.flight_time import leg_performance
from dynamics.geodesy import GeoPoint, inverse_deg
from dynamics.in_flight import time_to_point_s
from dynamics.task_geometry import ACCEPTANCE_RADIUS_M, WAIT_LEAD_S, Task, Visit, route_points
from tests.plans import fleet_plan, scenario_of
from mission.errors import MissionError
from planner.errors import PlannerError
from mission.items import (
    AltFrame,
    AttackEnd,
    Flavor,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionOptions,
    RoleKind,
    build_missions,
    compare_stored,
    location_item,
    with_attack_end,
)

RAW = {
    "vehicles": [
        {"name": "uav1", "aircraft": "c172p", "heading_deg": 90.0, "position": {"lat_deg": 47.0, "lon_deg": 7.95, "alt_m": 600.0}},
        {"name": "uav2", "aircraft": "c172p", "heading_deg": 90.0, "position": {"lat_deg": 47.01, "lon_deg": 7.95, "alt_m": 610.0}},
        {"name": "uav3", "aircraft": "J3Cub", "heading_deg": 90.0, "position": {"lat_deg": 47.02, "lon_deg": 7.95, "alt_m": 620.0}},
    ],
    "targets": [{"name": "t1", "position": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0}}],
    "tasks": {"classify_agl_m": 200.0, "attack_agl_m": 30.0, "verify_agl_m": 300.0, "altitude_step_m": 30.0,
              "sink": {"lat_deg": 47.02, "lon_deg": 8.0, "alt_m": 600.0}},
}
SCENARIO = scenario_of(RAW)
# the paper's first case: v1 classifies and attacks, v2 verifies (a minute later than it could), v3 goes to the sink
PLAN = {
    "status": "optimal",
    "tasks": [],
    "departures": [{"vehicle": 1, "delay": 0.0}, {"vehicle": 2, "delay": 60.0}, {"vehicle": 3, "delay": 0.0}],
    "routes": [
        {"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 73.0}, {"target": 1, "task": "attack", "time": 150.0}], "end": "attack"},
        {"vehicle": 2, "visits": [{"target": 1, "task": "verify", "time": 135.0}], "end": "sink"},
        {"vehicle": 3, "visits": [], "end": "sink"},
    ],
}
C172 = leg_performance("c172p")


def _cmds(items: list[MissionItem]) -> list[int]:
    return [it.command for it in items]


def test_ardupilot_layout_of_the_paper_plan() -> None:
    """Home, one waypoint per task at its altitude, the turnaround two turn radii past the target, a detour
    that spends a wait, termination or sink loiter; every waypoint with the acceptance radius."""
    m = build_missions(fleet_plan(PLAN, SCENARIO), SCENARIO)
    u1, u2, u3 = (m[n].items for n in ("uav1", "uav2", "uav3"))
    assert [r.kind for r in m["uav1"].roles] == [RoleKind.HOME, RoleKind.TASK, RoleKind.TURNAROUND, RoleKind.TASK, RoleKind.TERMINATE]
    assert [r.kind for r in m["uav2"].roles] == [RoleKind.HOME, RoleKind.DETOUR, RoleKind.TASK, RoleKind.SINK]
    assert _cmds(list(u3)) == [MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_UNLIM]
    for items in (u1, u2, u3):
        assert [it.seq for it in items] == list(range(len(items)))
    # home = the source, AMSL
    assert (u1[0].x, u1[0].y, u1[0].z, u1[0].frame) == (470000000, 79500000, 600.0, MavFrame.GLOBAL_INT)
    # task altitudes: target 400 + agl + (k-1) * 30
    assert (u1[1].x, u1[1].y, u1[1].z, u1[1].param2) == (470000000, 80000000, 600.0, ACCEPTANCE_RADIUS_M)
    # the turnaround: the classify is accepted 50 m short of the target, the loop's far point lies two turn
    # radii plus the acceptance radius on from there along the arrival course (due east), at attack height
    out = inverse_deg(47.0, 8.0, u1[2].lat_deg, u1[2].lon_deg)
    assert out.distance_m == pytest.approx(2.0 * C172.turn_radius_m, abs=0.5) and out.azimuth1_deg == pytest.approx(90.0, abs=0.05)
    assert (u1[2].z, u1[2].param2, u1[3].z) == (430.0, ACCEPTANCE_RADIUS_M, 430.0)
    assert u1[4].param1 == 1.0 and u1[4].frame == MavFrame.MISSION
    assert u2[2].z == 400.0 + 300.0 + 30.0  # verify above classify: three slots of each band apart (TaskHeights)
    # sink loiters stacked by vehicle
    assert (u2[3].x, u2[3].y, u2[3].z) == (470200000, 80000000, 630.0)
    assert u3[1].z == 660.0


def test_a_wait_is_flown_through_a_detour_abeam_the_way() -> None:
    """uav2 could verify at ~73 s; the plan has it at 135 s: a detour abeam the middle of the way, on the side
    it heads to, at least two turn radii from both ends, whose flight (model) takes the planned time less the lead."""
    m = build_missions(fleet_plan(PLAN, SCENARIO), SCENARIO)["uav2"]
    via = m.items[1]
    assert m.roles[1].task is Task.VERIFY and m.roles[2].planned_time_s == 135.0
    a = inverse_deg(47.01, 7.95, via.lat_deg, via.lon_deg).distance_m
    b = inverse_deg(via.lat_deg, via.lon_deg, 47.0, 8.0).distance_m
    assert a == pytest.approx(b, rel=0.01) and min(a, b) >= 2.0 * C172.turn_radius_m
    # heading due east, left of the line to the target (which runs east-south-east): the detour lies left of it (north)
    assert via.lat_deg > 47.005
    t_via = time_to_point_s(47.01, 7.95, 90.0, GeoPoint(via.lat_deg, via.lon_deg), C172, roll_deg=0.0)
    assert m.roles[1].planned_time_s == pytest.approx(t_via, abs=1.5)
    points = route_points(GeoPoint(47.01, 7.95, 610.0), 90.0, [Visit(GeoPoint(47.0, 8.0, 400.0), Task.VERIFY, 730.0, 135.0)], C172)
    assert [p.kind.value for p in points] == ["detour", "task"]
    assert (points[0].position.lat_deg, points[0].position.lon_deg) == pytest.approx((via.lat_deg, via.lon_deg), abs=1e-7)
    assert points[-1].time_s == pytest.approx(135.0 - WAIT_LEAD_S, abs=0.05)


def test_a_turnaround_stretches_its_loop_to_the_planned_attack() -> None:
    """A later attack lies further out: the loop's far point moves on along the arrival course, the model time
    of the attack is the planned time less the lead."""
    late = {**PLAN, "routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 73.0},
                                                         {"target": 1, "task": "attack", "time": 250.0}], "end": "attack"}]}
    m = build_missions(fleet_plan(late, SCENARIO), SCENARIO)["uav1"]
    out = inverse_deg(47.0, 8.0, m.items[2].lat_deg, m.items[2].lon_deg)
    assert out.distance_m > 2.0 * C172.turn_radius_m + 0.25 * C172.tas_m_s * (250.0 - 150.0)
    assert out.azimuth1_deg == pytest.approx(90.0, abs=0.05)
    points = route_points(GeoPoint(47.0, 7.95, 600.0), 90.0, [Visit(GeoPoint(47.0, 8.0, 400.0), Task.CLASSIFY, 600.0, 73.0),
                                                             Visit(GeoPoint(47.0, 8.0, 400.0), Task.ATTACK, 430.0, 250.0)], C172)
    assert points[-1].time_s == pytest.approx(250.0 - WAIT_LEAD_S, abs=0.05)


def test_a_descent_too_steep_for_the_leg_passes_over_and_loops_back() -> None:
    """A vehicle 600 m above its classify height, 3.8 km out: the direct leg is too short to descend at the
    sink rate; it passes over the target (APPROACH), flies out to a loop point and back, the task at its height
    no earlier than the descent allows."""
    sc = scenario_of({**RAW, "vehicles": [{**RAW["vehicles"][0], "position": {"lat_deg": 47.0, "lon_deg": 7.95, "alt_m": 1200.0}}]})
    plan = {"routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": math.nan}], "end": "sink"}]}
    m = build_missions(fleet_plan(plan, sc), sc)["uav1"]
    assert [r.kind for r in m.roles] == [RoleKind.HOME, RoleKind.APPROACH, RoleKind.LOOP, RoleKind.TASK, RoleKind.SINK]
    assert [it.z for it in m.items[1:4]] == [600.0, 600.0, 600.0]
    need_s = (600.0 - 5.0) / C172.sink_rate_m_s
    assert m.roles[3].planned_time_s == pytest.approx(need_s, abs=0.1)
    assert m.roles[1].planned_time_s < m.roles[2].planned_time_s < m.roles[3].planned_time_s


def test_relative_frame_on_ground_and_px4() -> None:
    """Relative altitudes subtract home; a vehicle on the ground takes off first; PX4 has no home item."""
    opts = MissionOptions(frame=AltFrame.RELATIVE, on_ground=True, home_alt_m={"uav1": 500.0})
    u1 = build_missions(fleet_plan(PLAN, SCENARIO), SCENARIO, opts)["uav1"]
    assert _cmds(list(u1.items))[:3] == [MavCmd.NAV_WAYPOINT, MavCmd.NAV_TAKEOFF, MavCmd.NAV_WAYPOINT]
    assert u1.items[0].frame == MavFrame.GLOBAL_INT and u1.items[0].z == 500.0
    assert u1.items[1].frame == MavFrame.GLOBAL_RELATIVE_ALT_INT and u1.items[1].z == 100.0 and u1.items[1].param1 == 15.0
    assert u1.items[2].z == 100.0  # 400 + 200 - 500
    px4 = build_missions(fleet_plan(PLAN, SCENARIO), SCENARIO, MissionOptions(flavor=Flavor.PX4))["uav3"].items
    assert _cmds(list(px4)) == [MavCmd.NAV_LOITER_UNLIM]
    assert px4[0].seq == 0


def test_attack_without_termination_is_its_waypoint_then_a_loiter_at_attack_height() -> None:
    """attack_end=loiter: the attack is the same waypoint over the target as with termination (done where it is
    passed, as every task), then an endless loiter there at attack height ends the mission instead of
    DO_FLIGHTTERMINATION; with_attack_end converts either way."""
    plain = build_missions(fleet_plan(PLAN, SCENARIO), SCENARIO)["uav1"]
    loiter = build_missions(fleet_plan(PLAN, SCENARIO), SCENARIO, MissionOptions(attack_end=AttackEnd.LOITER))["uav1"]
    assert _cmds(list(plain.items))[-2:] == [MavCmd.NAV_WAYPOINT, MavCmd.DO_FLIGHTTERMINATION]
    assert _cmds(list(loiter.items))[-2:] == [MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_UNLIM]
    assert all(a.identical(b) for a, b in zip(loiter.items[:-1], plain.items[:-1])) and len(loiter.items) == len(plain.items)
    attack, end = loiter.items[-2], loiter.items[-1]
    assert (attack.x, attack.y, attack.z, attack.param2) == (470000000, 80000000, 430.0, 50.0)
    assert (end.x, end.y, end.z, end.param2, end.seq) == (470000000, 80000000, 430.0, 0.0, attack.seq + 1)
    assert loiter.roles[-2].kind is RoleKind.TASK and loiter.roles[-2].task is Task.ATTACK
    assert [r.kind for r in (loiter.roles[-1], plain.roles[-1])] == [RoleKind.TERMINATE, RoleKind.TERMINATE]
    converted = with_attack_end(plain, AttackEnd.LOITER)
    assert all(a.identical(b) for a, b in zip(converted.items, loiter.items)) and len(converted.items) == len(loiter.items)
    back = with_attack_end(loiter, AttackEnd.TERMINATE)
    assert all(a.identical(b) for a, b in zip(back.items, plain.items)) and len(back.items) == len(plain.items)
    assert back.roles == plain.roles and converted.roles == loiter.roles


@pytest.mark.parametrize(
    ("plan", "message"),
    [
        ({"routes": "x"}, "test plan: not a plan written by avops plan"),
        ({"routes": [{"vehicle": 4, "visits": [], "end": "sink"}]}, r"routes\[0\].vehicle: expected 1..3, found 4"),
        ({"routes": [{"vehicle": 1, "visits": [{"target": 2, "task": "classify", "time": 1.0}], "end": "sink"}]},
         r"routes\[0\].visits\[0\].target: expected 1..1, found 2"),
        ({"routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "bomb", "time": 1.0}], "end": "sink"}]}, "BOMB"),
        ({"routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "attack", "time": 1.0},
                                               {"target": 1, "task": "verify", "time": 2.0}], "end": "attack"}]}, "after the attack"),
        ({"routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 1.0}], "end": "attack"}]},
         "do not end in an attack"),
    ],
)
def test_bad_plans_name_the_field(plan: dict, message: str) -> None:
    """A malformed plan raises a bad-input error (exit 2) naming the plan field (0-based JSON path)."""
    with pytest.raises((MissionError, PlannerError), match=message) as info:
        build_missions(fleet_plan(plan, SCENARIO), SCENARIO)
    assert info.value.exit_code == 2  # bad input


# What ArduPlane 4.5.6 SITL sent back for a mission we uploaded (probed by hand with this binary):
# item sent -> item read back
AP_READBACK = [
    (MissionItem(seq=1, frame=6, command=22, param1=15, param4=math.nan, x=470000000, y=80000000, z=50),
     MissionItem(seq=1, frame=3, command=22, param1=15.0, x=470000000, y=80000000, z=50.0)),
    (MissionItem(seq=2, frame=5, command=19, param1=30.7, param3=-80, param4=1, x=470010000, y=80010000, z=600.123),
     MissionItem(seq=2, frame=0, command=19, param1=30.0, param3=-1.0, param4=1.0, x=470010000, y=80010000, z=600.1199951171875)),
    (MissionItem(seq=3, frame=5, command=16, param1=3.5, param2=40.6, param4=math.nan, x=470020000, y=80020000, z=600.5),
     MissionItem(seq=3, frame=0, command=16, param2=40.0, x=470020000, y=80020000, z=600.5)),
    (MissionItem(seq=4, frame=5, command=178, param2=20.5, param3=-1),
     MissionItem(seq=4, frame=0, command=178, param2=20.5, param3=-1.0)),
    (MissionItem(seq=5, frame=5, command=18, param1=2.5, param3=-300, param4=1, x=470030000, y=80030000, z=600),
     MissionItem(seq=5, frame=0, command=18, param1=2.0, param3=-300.0, param4=1.0, x=470030000, y=80030000, z=600.0)),
    (MissionItem(seq=6, frame=5, command=177, param1=3, param2=2),
     MissionItem(seq=6, frame=0, command=177, param1=3.0, param2=2.0)),
    (MissionItem(seq=7, frame=5, command=17, param3=-90.5, x=470040000, y=80040000, z=550),
     MissionItem(seq=7, frame=0, command=17, param3=-90.0, x=470040000, y=80040000, z=550.0)),
]
HOME_SENT = MissionItem(seq=0, frame=5, command=16, x=470000000, y=80000000, z=500)
HOME_BACK = MissionItem(seq=0, frame=0, command=16, x=469999999, y=79999999, z=500.0999755859375)


def test_ardupilot_readback_compares_equal() -> None:
    """What ArduPlane stores (rounded params, dropped fields, frames without _INT, home rewritten) is a match."""
    sent = [HOME_SENT] + [a for a, _ in AP_READBACK]
    got = [HOME_BACK] + [b for _, b in AP_READBACK]
    assert compare_stored(sent, got) == []
    assert compare_stored(sent, sent) == []  # an autopilot that stores everything exactly matches as well


@pytest.mark.parametrize(
    ("index", "change", "field"),
    [
        (2, {"param2": 41.0}, "item 3"),  # acceptance radius
        (1, {"param1": 31.0}, "item 2"),  # loiter time
        (1, {"param4": 0.0}, "item 2"),  # exit on the tangent
        (6, {"param3": 90.0}, "item 7"),  # loiter direction
        (2, {"x": 470020001}, "item 3"),  # latitude
        (2, {"z": 600.6}, "item 3: z"),  # altitude beyond a centimetre
        (0, {"frame": 0}, "item 1"),  # relative vs AMSL
        (5, {"param2": 3.0}, "item 6"),  # jump count
    ],
)
def test_readback_differences_are_found(index: int, change: dict, field: str) -> None:
    """A difference in a field ArduPilot keeps is reported with its item number."""
    from dataclasses import replace

    sent = [HOME_SENT] + [a for a, _ in AP_READBACK]
    got = [HOME_BACK] + [b for _, b in AP_READBACK]
    got[index + 1] = replace(got[index + 1], **change)
    problems = compare_stored(sent, got)
    assert problems and problems[0].startswith(field)


def test_missing_items_are_reported() -> None:
    """A read-back with fewer items (ArduPilot keeps what it accepted before refusing one) is a difference."""
    sent = [HOME_SENT] + [a for a, _ in AP_READBACK]
    got = [HOME_BACK] + [b for _, b in AP_READBACK][:-1]
    assert compare_stored(sent, got)[0] == "count: sent 8 items, read back 7"


def test_location_items_are_built_as_missions_build_their_waypoints() -> None:
    """location_item (the characterisation's and the SITL benchmark's missions) gives every waypoint and loiter of a
    built mission back from its position and command alone: a waypoint with the acceptance radius, e7 rounded."""
    built = [it for m in build_missions(fleet_plan(PLAN, SCENARIO), SCENARIO).values() for it in m.items[1:]
             if it.command in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_UNLIM)]
    assert len(built) == 7
    for it in built:
        again = location_item(it.seq, GeoPoint(it.lat_deg, it.lon_deg, it.z), MavCmd(it.command), param3=it.param3)
        assert again.identical(it), (it, again)
    home = location_item(0, GeoPoint(47.0, 7.95, 600.0), param2=0.0)
    assert (home.x, home.y, home.z, home.param2, home.frame) == (470000000, 79500000, 600.0, 0.0, MavFrame.GLOBAL_INT)


def test_item_values_are_mission_item_int_types() -> None:
    """Params and z become float32, x/y must be int32; bad values raise naming the field."""
    it = MissionItem(seq=1, frame=5, command=16, param1=0.1, z=123.456)
    assert it.param1 == 0.10000000149011612 and it.z == 123.45600128173828
    with pytest.raises(MissionError, match="x: expected an int32"):
        MissionItem(seq=1, frame=5, command=16, x=2**31)
    with pytest.raises(MissionError, match="param2: expected a finite float32 or NaN"):
        MissionItem(seq=1, frame=5, command=16, param2=math.inf)
    with pytest.raises(MissionError, match="z: expected a float32"):
        MissionItem(seq=1, frame=5, command=16, z=1e39)


def test_the_route_track_is_the_models_path_through_the_waypoints() -> None:
    """`route_track` (what /routes and the map draw): starts at the start, no gap longer than a step's flight, passes
    every waypoint of `route_points` at its acceptance, and flies the turns (a c172p heading north to a target 4 km
    east turns through about a turn radius off the straight line)."""
    from dynamics.geodesy import direct, inverse
    from dynamics.task_geometry import route_track

    start = GeoPoint(47.0, 8.0, 1500.0)
    target = direct(start, 90.0, 4000.0).with_alt(900.0)
    visits = [Visit(target, Task.CLASSIFY, 1100.0, None), Visit(target, Task.ATTACK, 950.0, None)]
    wind = (8.0, 270.0)
    points = route_points(start, 0.0, visits, C172, *wind)
    track = route_track(start, 0.0, visits, C172, *wind, step_s=2.0)
    assert track[0] == start
    step_m = 2.0 * (C172.tas_m_s + wind[0])
    assert max(inverse(a, b).distance_m for a, b in zip(track, track[1:])) <= step_m + 1e-6
    for p in points:
        assert min(inverse(p.position, q).distance_m for q in track) <= ACCEPTANCE_RADIUS_M + 1.0, p
    # the first turn: a quarter circle to the right before the straight east, so the track bulges north of the
    # start-target line by about the turn radius (the straight line would never leave it)
    north_of_line = max(inverse_deg(start.lat_deg, q.lon_deg, q.lat_deg, q.lon_deg).distance_m for q in track[: len(track) // 3])
    assert 0.8 * C172.turn_radius_m < north_of_line < 1.5 * C172.turn_radius_m
