"""Pins plan → mission items (layout, altitudes, frames, flavors) and the read-back comparison as ArduPilot stores items."""

from __future__ import annotations

import math

import pytest

from dynamics.geodesy import inverse_deg
from mission.errors import MissionError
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
    plan_to_missions,
    with_attack_end,
)

SCENARIO = {
    "vehicles": [
        {"name": "uav1", "position": {"lat_deg": 47.0, "lon_deg": 7.95, "alt_m": 600.0}},
        {"name": "uav2", "position": {"lat_deg": 47.01, "lon_deg": 7.95, "alt_m": 610.0}},
        {"name": "uav3", "position": {"lat_deg": 47.02, "lon_deg": 7.95, "alt_m": 620.0}},
    ],
    "targets": [{"name": "t1", "position": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 400.0}}],
    "tasks": {"classify_agl_m": 200.0, "attack_agl_m": 30.0, "verify_agl_m": 150.0, "altitude_step_m": 30.0,
              "sink": {"lat_deg": 47.02, "lon_deg": 8.0, "alt_m": 600.0}},
}
# the paper's first case: v1 classifies and attacks, v2 verifies, v3 goes to the sink
PLAN = {
    "status": "optimal",
    "tasks": [],
    "departures": [{"vehicle": 1, "delay": 0.0}, {"vehicle": 2, "delay": 12.5}, {"vehicle": 3, "delay": 0.0}],
    "routes": [
        {"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 3.7}, {"target": 1, "task": "attack", "time": 3.81}], "end": "attack"},
        {"vehicle": 2, "visits": [{"target": 1, "task": "verify", "time": 4.24}], "end": "sink"},
        {"vehicle": 3, "visits": [], "end": "sink"},
    ],
}


def _cmds(items: list[MissionItem]) -> list[int]:
    return [it.command for it in items]


def test_ardupilot_layout_of_the_paper_plan() -> None:
    """Home, staged departure loiter, one item per task at its altitude, termination or sink loiter."""
    m = plan_to_missions(PLAN, SCENARIO)
    assert _cmds(m["uav1"]) == [MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_TIME, MavCmd.NAV_WAYPOINT, MavCmd.NAV_WAYPOINT,
                                MavCmd.NAV_WAYPOINT, MavCmd.DO_FLIGHTTERMINATION]
    assert _cmds(m["uav2"]) == [MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_TIME, MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_UNLIM]
    assert _cmds(m["uav3"]) == [MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_TIME, MavCmd.NAV_LOITER_UNLIM]
    for items in m.values():
        assert [it.seq for it in items] == list(range(len(items)))
    u1, u2, u3 = m["uav1"], m["uav2"], m["uav3"]
    # home = the source, AMSL
    assert (u1[0].x, u1[0].y, u1[0].z, u1[0].frame) == (470000000, 79500000, 600.0, MavFrame.GLOBAL_INT)
    # departure: d_v seconds at the source, leaving on the tangent toward the next item
    assert (u2[1].param1, u2[1].param4, u2[1].x, u2[1].y, u2[1].z) == (12.5, 1.0, 470100000, 79500000, 610.0)
    # task altitudes: target 400 + agl + (k-1) * 30
    assert (u1[2].x, u1[2].y, u1[2].z, u1[2].param2) == (470000000, 80000000, 600.0, 50.0)
    # the turnaround: out 2 turn radii (2 x 150 m) past the target along the arrival course (due east
    # here), descending to attack height, then back over the target where the attack ends
    out_m = inverse_deg(47.0, 8.0, u1[3].lat_deg, u1[3].lon_deg)
    assert out_m.distance_m == pytest.approx(300.0, abs=0.02) and out_m.azimuth1_deg == pytest.approx(90.0, abs=0.05)
    assert (u1[3].z, u1[3].param2) == (430.0, 50.0)
    assert u1[4].z == 430.0
    assert u1[5].param1 == 1.0 and u1[5].frame == MavFrame.MISSION
    assert u2[2].z == 400.0 + 150.0 + 30.0
    # sink loiters stacked by vehicle
    assert (u2[3].x, u2[3].y, u2[3].z) == (470200000, 80000000, 630.0)
    assert u3[2].z == 660.0


def test_departure_via_and_per_vehicle_loiter_radius() -> None:
    """`departure_via`: a detour waypoint at the height of the item after it replaces the timed loiter,
    or (None) no departure item at all; each vehicle's loiters use its own radius."""
    opts = MissionOptions(departure_via={"uav2": (47.03, 7.97), "uav1": None}, vehicle_loiter_radius_m={"uav2": 700.0, "uav3": 400.0},
                          loiter_radius_m=80.0)
    m = build_missions(PLAN, SCENARIO, opts)
    u1, u2, u3 = m["uav1"], m["uav2"], m["uav3"]
    assert _cmds(u1.items) == [MavCmd.NAV_WAYPOINT, MavCmd.NAV_WAYPOINT, MavCmd.NAV_WAYPOINT, MavCmd.NAV_WAYPOINT, MavCmd.DO_FLIGHTTERMINATION]
    assert [r.kind for r in u1.roles[:2]] == [RoleKind.HOME, RoleKind.TASK]
    assert _cmds(u2.items) == [MavCmd.NAV_WAYPOINT, MavCmd.NAV_WAYPOINT, MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_UNLIM]
    via = u2.items[1]
    assert (via.x, via.y, via.z, via.param2) == (470300000, 79700000, u2.items[2].z, 50.0)
    assert u2.roles[1] == u2.roles[1].__class__(RoleKind.DEPARTURE, planned_time_s=12.5)
    assert [it.seq for it in u2.items] == [0, 1, 2, 3] and u2.task_seqs()[2].task == "verify"
    assert u2.items[3].param3 == 700.0  # the sink loiter, on uav2's own circle
    assert (u3.items[1].command, u3.items[1].param3, u3.items[2].param3) == (MavCmd.NAV_LOITER_TIME, 400.0, 400.0)


def test_detours_go_before_their_visit_at_its_height() -> None:
    """`detours`: a waypoint before visit n (1-based), at that task's height, its role DETOUR naming the task."""
    m = build_missions(PLAN, SCENARIO, MissionOptions(detours={"uav1": {2: (47.01, 7.99)}}))["uav1"]
    assert [r.kind for r in m.roles] == [RoleKind.HOME, RoleKind.DEPARTURE, RoleKind.TASK, RoleKind.DETOUR, RoleKind.TURNAROUND,
                                         RoleKind.TASK, RoleKind.TERMINATE]
    detour = m.items[3]
    assert (detour.command, detour.x, detour.y, detour.z) == (MavCmd.NAV_WAYPOINT, 470100000, 79900000, 430.0)
    assert (m.roles[3].target, m.roles[3].task) == ("t1", "attack")
    assert [it.seq for it in m.items] == list(range(7))


def test_roles_carry_targets_tasks_and_planned_times() -> None:
    """Each task item knows its target, task and planned time; the departure knows d_v."""
    vm = build_missions(PLAN, SCENARIO)
    roles = vm["uav1"].roles
    assert [r.kind for r in roles] == [RoleKind.HOME, RoleKind.DEPARTURE, RoleKind.TASK, RoleKind.TURNAROUND, RoleKind.TASK,
                                       RoleKind.TERMINATE]
    assert (roles[2].target, roles[2].task, roles[2].planned_time_s) == ("t1", "classify", 3.7)
    assert (roles[4].task, roles[4].planned_time_s) == ("attack", 3.81)
    assert vm["uav1"].end == "attack" and vm["uav2"].end == "sink" and vm["uav3"].end == "sink"
    assert vm["uav2"].roles[1].planned_time_s == 12.5


def test_relative_frame_on_ground_and_px4() -> None:
    """Relative altitudes subtract home; a vehicle on the ground takes off first; PX4 has no home item."""
    opts = MissionOptions(frame=AltFrame.RELATIVE, on_ground=True, home_alt_m={"uav1": 500.0})
    u1 = build_missions(PLAN, SCENARIO, opts)["uav1"]
    assert _cmds(list(u1.items))[:3] == [MavCmd.NAV_WAYPOINT, MavCmd.NAV_TAKEOFF, MavCmd.NAV_LOITER_TIME]
    assert u1.items[0].frame == MavFrame.GLOBAL_INT and u1.items[0].z == 500.0
    assert u1.items[1].frame == MavFrame.GLOBAL_RELATIVE_ALT_INT and u1.items[1].z == 100.0 and u1.items[1].param1 == 15.0
    assert u1.items[3].z == 100.0  # 400 + 200 - 500
    no_turn = build_missions(PLAN, SCENARIO, MissionOptions(turnaround_radii=0))["uav1"]
    assert [r.kind for r in no_turn.roles].count(RoleKind.TURNAROUND) == 0
    wide = build_missions(PLAN, SCENARIO, MissionOptions(turn_radius_m={"uav1": 400.0}))["uav1"]
    assert inverse_deg(47.0, 8.0, wide.items[3].lat_deg, wide.items[3].lon_deg).distance_m == pytest.approx(800.0, abs=0.05)
    px4 = plan_to_missions(PLAN, SCENARIO, flavor="px4")
    assert _cmds(px4["uav3"]) == [MavCmd.NAV_LOITER_TIME, MavCmd.NAV_LOITER_UNLIM]
    assert px4["uav3"][0].seq == 0


def test_attack_without_termination_is_a_loiter_at_attack_height() -> None:
    """attack_end=loiter ends the attacker's mission in NAV_LOITER_UNLIM over the target; with_attack_end converts."""
    loiter = build_missions(PLAN, SCENARIO, MissionOptions(attack_end=AttackEnd.LOITER))["uav1"]
    assert _cmds(list(loiter.items))[-1] == MavCmd.NAV_LOITER_UNLIM
    assert (loiter.items[-1].x, loiter.items[-1].y, loiter.items[-1].z) == (470000000, 80000000, 430.0)
    assert loiter.roles[-1].kind is RoleKind.TASK and loiter.roles[-1].task == "attack"
    converted = with_attack_end(build_missions(PLAN, SCENARIO)["uav1"], AttackEnd.LOITER)
    assert all(a.identical(b) for a, b in zip(converted.items, loiter.items)) and len(converted.items) == len(loiter.items)


@pytest.mark.parametrize(
    ("plan", "message"),
    [
        ({"routes": "x"}, "routes: expected a list"),
        ({"routes": [{"vehicle": 4, "visits": []}]}, r"routes\[0\].vehicle: expected 1..3"),
        ({"routes": [{"vehicle": 1, "visits": [{"target": 2, "task": "classify"}]}]}, r"visits\[0\].target: expected 1..1"),
        ({"routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "bomb"}]}]}, r"visits\[0\].task: expected one of"),
        ({"routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "attack"}, {"target": 1, "task": "verify"}]}]}, "after the attack"),
        ({"routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "classify"}], "end": "attack"}]}, "do not end in an attack"),
    ],
)
def test_bad_plans_name_the_field(plan: dict, message: str) -> None:
    """A malformed plan raises MissionError naming the plan field (0-based JSON path)."""
    with pytest.raises(MissionError, match=message) as info:
        build_missions(plan, SCENARIO)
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
