"""Pins the executive's pacing arithmetic and how `avops run` spends a departure delay, against closed forms."""

from __future__ import annotations

import math

import pytest

from mission.pacing import may_hold, slowest_arrival_s
from mission.run import pacing_floor_m_s, pacing_top_m_s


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


def test_a_paced_aircraft_is_timed_on_its_cruise_path() -> None:
    """Slowed by pacing an aircraft keeps its cruise turn radius (`LegPerformance.paced`: it banks less), faster it
    turns at its bank limit (radius as airspeed squared). A point 30 deg off a T-6's nose 700 m out is inside its
    cruise turn circle (~1010 m): timed at its pacing floor (63 m/s) it is still the long way round, the cruise
    path at the floor's speed (the executive and `avops vehicle` fly the same: test_vehicle_mission), not the
    short way its bank limit would turn at that speed (~495 m)."""
    from dynamics.flight_time import leg_performance
    from dynamics.geodesy import GeoPoint, direct
    from dynamics.in_flight import time_to_point_s

    perf = leg_performance("t6texan2")
    floor = pacing_floor_m_s("t6texan2")
    slow, fast = perf.paced(floor), perf.paced(1.2 * perf.tas_m_s)
    assert slow.tas_m_s == floor and slow.turn_radius_m == pytest.approx(perf.turn_radius_m, rel=1e-12)
    assert fast == perf.at_airspeed(1.2 * perf.tas_m_s)
    assert fast.turn_radius_m == pytest.approx(1.44 * perf.turn_radius_m, rel=1e-12)
    assert perf.paced(perf.tas_m_s) is perf
    start = GeoPoint(47.0, 8.0)
    point = direct(start, 30.0, 700.0)
    t_slow = time_to_point_s(start.lat_deg, start.lon_deg, 0.0, point, slow)
    t_cruise = time_to_point_s(start.lat_deg, start.lon_deg, 0.0, point, perf)
    t_tight = time_to_point_s(start.lat_deg, start.lon_deg, 0.0, point, perf.at_airspeed(floor))
    assert t_cruise > 2.0 * math.pi * perf.turn_radius_m / perf.tas_m_s * 0.5  # the long way: over half a circle
    # the same path, at 63 instead of 90 m/s (the roll-in lag is a time, the same at both)
    lag = perf.turn_entry_lag_s
    assert (t_slow - lag) == pytest.approx((t_cruise - lag) * perf.tas_m_s / floor, rel=0.02)
    assert (700.0 - 50.0) / floor < t_tight < 760.0 / floor  # the bank limit's short way, not flown


def test_a_point_the_ground_track_already_runs_through_is_reached_straight_on() -> None:
    """A T-6 300 m short of its waypoint and 30 m beside its track (the point inside its 1 km turn circle) enters
    the 50 m acceptance circle flying straight on: (300 - 40) m at 90 m/s, not a loop (the demo's verify held for
    a predecessor read as 83 s from its attack 1 s before it, then looped: +57 s); 60 m beside, the track misses
    the circle and the way is the turn's."""
    from dynamics.flight_time import leg_performance
    from dynamics.geodesy import GeoPoint, direct
    from dynamics.in_flight import time_to_point_s

    perf = leg_performance("t6texan2")
    point = GeoPoint(47.0, 8.0)
    beside = direct(point, 270.0, 30.0)
    start = direct(beside, 180.0, 300.0)  # heading north, the point 300 m ahead and 30 m to the right
    assert time_to_point_s(start.lat_deg, start.lon_deg, 0.0, point, perf) == pytest.approx((300.0 - 40.0) / perf.tas_m_s, abs=1e-3)
    wide = direct(direct(point, 270.0, 60.0), 180.0, 300.0)
    assert time_to_point_s(wide.lat_deg, wide.lon_deg, 0.0, point, perf) > 300.0 / perf.tas_m_s + 10.0


def test_a_wings_level_aircraft_is_timed_with_its_roll_in() -> None:
    """A T-6 wings level, its target 3.1 km out and 72 deg to the left of its nose (the demo's way out of its detour
    point), needs the roll-in the model's legs start with: timed from there the rest of its way is the model's leg,
    to the hundredth; banked at its limit to the left it has none of the lag left, and banked right at the limit
    twice the lag. Timed without the lag, the demo's T-6 was read 2 s early there and held for a 0.1 s deficit
    (3.9 s after its window at t1, 0.7 s at t2, in 1 of 3 runs)."""
    from dynamics.flight_time import leg_performance
    from dynamics.geodesy import GeoPoint, direct
    from dynamics.in_flight import remaining_lag_s, time_to_point_s
    from dynamics.task_geometry import Task, Visit, route_points

    perf = leg_performance("t6texan2", "light")
    start = GeoPoint(46.9775, 8.024, 740.0)
    target = direct(start, 36.2 - 72.4, 3100.0).with_alt(540.0)
    model_s = route_points(start, 36.2, [Visit(target, Task.VERIFY, 740.0, None)], perf, 5.0, 250.0)[-1].time_s
    level_s = time_to_point_s(start.lat_deg, start.lon_deg, 36.2, target, perf, 5.0, 250.0, roll_deg=0.0)
    assert level_s == pytest.approx(model_s, abs=0.01)
    unknown_s = time_to_point_s(start.lat_deg, start.lon_deg, 36.2, target, perf, 5.0, 250.0)
    assert perf.turn_entry_lag_s < level_s - unknown_s < 1.5 * perf.turn_entry_lag_s  # the lag and the wider turn after it
    limit_deg = math.degrees(math.atan(perf.tas_m_s * math.radians(perf.turn_rate_deg_s) / 9.80665))
    banked_s = time_to_point_s(start.lat_deg, start.lon_deg, 36.2, target, perf, 5.0, 250.0, roll_deg=-limit_deg)
    assert banked_s == pytest.approx(unknown_s, abs=1e-9)
    assert remaining_lag_s(perf, 0.5 * limit_deg) == pytest.approx(0.5 * perf.turn_entry_lag_s, rel=1e-12)
    assert remaining_lag_s(perf, -limit_deg) == pytest.approx(2.0 * perf.turn_entry_lag_s, rel=1e-12)
    assert remaining_lag_s(perf, 1.5 * limit_deg) == 0.0
    # a point straight ahead needs no roll: no lag whatever the bank
    ahead = direct(start, 36.2, 3100.0)
    assert time_to_point_s(start.lat_deg, start.lon_deg, 36.2, ahead, perf, roll_deg=0.0) == pytest.approx(
        time_to_point_s(start.lat_deg, start.lon_deg, 36.2, ahead, perf), abs=1e-9)


def test_a_hold_near_its_target_loiters_clear_of_it() -> None:
    """A vehicle 500 m from its target, to be held with 1200 m of clearance, loiters 1200 m out on the line from the
    target through it; one 3 km out loiters where it is."""
    from dynamics.geodesy import GeoPoint, direct, inverse_deg
    from dynamics.in_flight import hold_centre_deg

    target = GeoPoint(47.0, 8.0)
    near = direct(target, 230.0, 500.0)
    lat, lon = hold_centre_deg(near.lat_deg, near.lon_deg, target.lat_deg, target.lon_deg, 1200.0)
    out = inverse_deg(target.lat_deg, target.lon_deg, lat, lon)
    assert out.distance_m == pytest.approx(1200.0, abs=1e-6) and out.azimuth1_deg % 360.0 == pytest.approx(230.0, abs=1e-6)
    far = direct(target, 40.0, 3000.0)
    assert hold_centre_deg(far.lat_deg, far.lon_deg, target.lat_deg, target.lon_deg, 1200.0) == (far.lat_deg, far.lon_deg)


@pytest.mark.parametrize(("heading_deg", "ccw"), [(0.0, True), (100.0, False), (20.0, True), (260.0, False), (200.0, False)])
def test_a_held_vehicle_circles_away_from_its_target(heading_deg: float, ccw: bool) -> None:
    """The target 1.4 km due east of the vehicle: nose north (target 90 deg right) or 20 deg (70 deg right), it circles
    counter-clockwise (left, away); nose 100, 200 or 260 deg (target to the left), clockwise."""
    from dynamics.geodesy import GeoPoint, direct
    from dynamics.in_flight import hold_counter_clockwise

    vehicle = GeoPoint(47.0, 8.0)
    target = direct(vehicle, 90.0, 1400.0)
    assert hold_counter_clockwise(vehicle.lat_deg, vehicle.lon_deg, heading_deg, target.lat_deg, target.lon_deg) is ccw


def test_no_hold_inside_the_acceptance_radius() -> None:
    """A vehicle is held (for a predecessor or for its window) only farther from its task than the acceptance radius
    (50 m): inside it the task is being done."""
    assert may_hold(50.1) and may_hold(117.0) and may_hold(math.inf)
    assert not may_hold(50.0) and not may_hold(20.0) and not may_hold(0.0)
