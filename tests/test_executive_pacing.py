"""Pins the executive's pacing arithmetic and how `avops run` spends a departure delay, against closed forms."""

from __future__ import annotations

import math

import pytest

from dynamics.geodesy import inverse_deg
from mission.executive import DECEL_M_S2, slowest_arrival_s
from mission.run import pacing_floor_m_s, pacing_top_m_s, wait_via


def test_slowest_arrival_closed_forms() -> None:
    """Slowing from 90 to 63 m/s at 0.6 m/s^2 takes 45 s and 3442.5 m; beyond, the floor speed; within, the quadratic."""
    assert slowest_arrival_s(10_000.0, 90.0, 0.0, 63.0, 0.6) == pytest.approx(45.0 + (10_000.0 - 3442.5) / 63.0, abs=1e-9)
    assert slowest_arrival_s(1000.0, 90.0, 0.0, 63.0, 0.6) == pytest.approx((90.0 - math.sqrt(8100.0 - 1200.0)) / 0.6, abs=1e-9)
    # continuous where the slowing ends
    assert slowest_arrival_s(3442.5, 90.0, 0.0, 63.0, 0.6) == pytest.approx(45.0, abs=1e-9)
    # a 5 m/s tailwind adds to both speeds: the same slowing, 5 m/s faster over the ground
    assert slowest_arrival_s(10_000.0, 90.0, 5.0, 63.0, 0.6) == pytest.approx(45.0 + (10_000.0 - 0.5 * (95.0 + 68.0) * 45.0) / 68.0, abs=1e-9)
    # already at (or below) the floor: distance over ground speed
    assert slowest_arrival_s(6300.0, 60.0, 3.0, 63.0, 0.6) == pytest.approx(100.0, abs=1e-9)
    # a headwind stronger than the floor: never below 1 m/s over the ground
    assert slowest_arrival_s(100.0, 30.0, -40.0, 20.0, 0.6) == pytest.approx(100.0)


def test_pacing_range_of_the_registry_aircraft() -> None:
    """Floor 5 % above the minimum airspeed; top 20 % above cruise, never above the maximum."""
    assert pacing_floor_m_s("t6texan2") == pytest.approx(63.0)
    assert pacing_top_m_s("t6texan2") == pytest.approx(108.0)
    assert pacing_top_m_s("c172p") == pytest.approx(61.68)
    assert pacing_top_m_s("J3Cub") == pytest.approx(43.2)


def test_a_wait_absorbed_by_pacing_or_flown_as_a_detour() -> None:
    """The demo's T-6, 5.07 km south of t1 heading north, first task at 77.3 s: pacing down to 63 m/s over
    the 55.3 s leg absorbs 14.06 s, of which 80 % is used; a 22 s delay becomes a detour abeam the line."""
    start, target = (46.955024, 8.0, 700.0), (47.0, 8.0, 650.0)
    leg_s = 77.3 - 22.0
    absorbable_s = slowest_arrival_s(90.0 * leg_s, 90.0, 0.0, 63.0, DECEL_M_S2) - leg_s
    assert absorbable_s == pytest.approx(45.0 + (90.0 * leg_s - 3442.5) / 63.0 - leg_s, abs=1e-9)  # 14.06 s
    assert wait_via("t6texan2", start, 0.0, target, 0.8 * absorbable_s - 0.01, leg_s, 5.0, 250.0) is None
    assert wait_via("t6texan2", start, 0.0, target, 0.8 * absorbable_s + 0.01, leg_s, 5.0, 250.0) is not None
    via = wait_via("t6texan2", start, 0.0, target, 22.0, leg_s, 5.0, 250.0)
    assert via is not None
    a = inverse_deg(start[0], start[1], via[0], via[1]).distance_m
    b = inverse_deg(via[0], via[1], target[0], target[1]).distance_m
    assert a == pytest.approx(b, abs=1.0)
    # 21 s more at ~90 m/s is ~1.9 km more path, less what the turns add: abeam by 1.5-2.5 km
    half = inverse_deg(start[0], start[1], target[0], target[1]).distance_m / 2.0
    assert 1500.0 < math.sqrt(a * a - half * half) < 2500.0


def _two_target_mission(gap_s: float, same_target: bool = False):  # type: ignore[no-untyped-def]
    from mission.items import MissionOptions, build_missions

    scenario = {
        "vehicles": [{"name": "uav1", "position": {"lat_deg": 47.0, "lon_deg": 7.95, "alt_m": 650.0}}],
        "targets": [{"name": "t1", "position": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 450.0}},
                    {"name": "t2", "position": {"lat_deg": 47.054, "lon_deg": 8.0, "alt_m": 450.0}}],  # 6 km north of t1
        "tasks": {"classify_agl_m": 200.0, "verify_agl_m": 200.0, "attack_agl_m": 30.0, "altitude_step_m": 30.0},
    }
    second = {"target": 1, "task": "attack", "time": 74.0 + gap_s} if same_target else {"target": 2, "task": "verify", "time": 74.0 + gap_s}
    plan = {"departures": [{"vehicle": 1, "delay": 0.0}],
            "routes": [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 74.0}, second], "end": "attack" if same_target else "sink"}]}
    return build_missions(plan, scenario, MissionOptions(departure_via={"uav1": None}))["uav1"]


def test_waits_between_tasks_become_detours() -> None:
    """A c172p classifying t1 (arriving due east) then verifying t2 6 km north (~117 s at cruise, after a 90°
    turn): a 200 s gap is a detour before the verify, on the side it heads to, at least two turn radii from both targets and abeam the middle;
    a gap pacing absorbs, or a classify → attack turnaround, is none."""
    from dynamics.aircraft import performance
    from mission.run import between_tasks_via

    detours = between_tasks_via(_two_target_mission(200.0), "c172p", 0.0, 0.0)
    assert list(detours) == [2]
    lat, lon = detours[2]
    a = inverse_deg(47.0, 8.0, lat, lon).distance_m
    b = inverse_deg(lat, lon, 47.054, 8.0).distance_m
    assert a == pytest.approx(b, abs=1.0) and a >= 2.0 * performance("c172p").turn_radius_m
    # it passes t1 heading due east, so the detour lies east of the line t1 -> t2
    assert lon > 8.0
    assert between_tasks_via(_two_target_mission(125.0), "c172p", 0.0, 0.0) == {}
    assert between_tasks_via(_two_target_mission(200.0, same_target=True), "c172p", 0.0, 0.0) == {}
