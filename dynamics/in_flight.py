"""The flight geometry asked in flight: time to a point, the roll-in left, the approach turn, holds, the track ahead."""

from __future__ import annotations

import math
from dataclasses import replace

from dynamics import dubins
from dynamics.geodesy import GeoPoint, LocalFrame, direct, inverse_deg
from dynamics.task_geometry import (ACCEPTANCE_RADIUS_M, SMALL_TURN_DEG, Approach, LegPerformance, direct_approach,
                                    ground_velocity, reach)


def time_to_point_s(lat_deg: float, lon_deg: float, heading_deg: float, point: GeoPoint, perf: LegPerformance,
                    wind_speed_m_s: float = 0.0, wind_from_deg: float = 0.0, roll_deg: float | None = None) -> float:
    """Model time (s, at `perf`'s airspeed) from an aircraft in flight (position, nose) to a waypoint's acceptance:
    what is left of a leg, with what rolling from `roll_deg` (right positive, MAVLink's ATTITUDE; None: no lag)
    leaves of the turn-entry lag (a T-6 timed without it on its way out of a detour point, wings level before a
    100 deg turn, was read 2 s early and held for a 0.1 s "deficit"). A ground track already running through the
    acceptance circle ahead enters it straight on (a point close in, a little off the nose, is inside the turn
    circle: the turn-then-straight way would be a loop the autopilot never flies)."""
    e, n = LocalFrame(point).to_enu_deg(lat_deg, lon_deg)
    if math.hypot(e, n) <= ACCEPTANCE_RADIUS_M:
        return 0.0
    we, wn = dubins.wind_vector_m_s(wind_speed_m_s, wind_from_deg)
    ge, gn = ground_velocity(heading_deg % 360.0, perf.tas_m_s, we, wn)
    gs = math.hypot(ge, gn)
    if gs > 0.0:
        along = -(e * ge + n * gn) / gs  # the point's distance ahead along the ground track
        cross_sq = e * e + n * n - along * along
        if along > 0.0 and cross_sq <= ACCEPTANCE_RADIUS_M ** 2:
            return (along - math.sqrt(ACCEPTANCE_RADIUS_M ** 2 - cross_sq)) / gs
    pose = dubins.Pose(e, n, heading_deg % 360.0)
    # the lag-free approach says how the way begins; it is also the way itself when no roll-in is left (the
    # executive asks this of every vehicle twice a simulated second: it is solved once)
    plain = replace(perf, turn_entry_lag_s=0.0)
    first = direct_approach(pose, plain, we, wn) if roll_deg is not None and math.isfinite(roll_deg) else None
    sign, angle = _first_turn(first) if first is not None else (0, 0.0)
    lag_s = remaining_lag_s(perf, sign * roll_deg) if angle >= SMALL_TURN_DEG else 0.0  # type: ignore[operator]
    t, _, _ = reach(pose, 0.0, 0.0, replace(perf, turn_entry_lag_s=lag_s), we, wn, approach=first if lag_s == 0.0 else None)
    return max(0.0, t)


def remaining_lag_s(perf: LegPerformance, roll_into_turn_deg: float) -> float:
    """The turn-entry lag (fitted from wings level) left to an aircraft banked `roll_into_turn_deg` toward its turn
    (negative: away): rolling at a steady rate, none at the bank limit, twice the whole from the opposite one."""
    limit_deg = math.degrees(math.atan(perf.tas_m_s * math.radians(perf.turn_rate_deg_s) / 9.80665))
    return perf.turn_entry_lag_s * min(2.0, max(0.0, 1.0 - roll_into_turn_deg / limit_deg))


def approach_turn(lat_deg: float, lon_deg: float, heading_deg: float, point: GeoPoint, perf: LegPerformance,
                  wind_speed_m_s: float = 0.0, wind_from_deg: float = 0.0) -> tuple[int, float]:
    """How the model's way to a waypoint begins from an aircraft in flight (position, nose): the turn's
    direction (+1 right, -1 left, 0 none) and angle (degrees). An autopilot that turns this way, at its
    bank limit, until its ground track points at the waypoint flies the model's path; turning the short
    way instead can meet a point inside its turn circle, which it then never points at."""
    e, n = LocalFrame(point).to_enu_deg(lat_deg, lon_deg)
    we, wn = dubins.wind_vector_m_s(wind_speed_m_s, wind_from_deg)
    return _first_turn(direct_approach(dubins.Pose(e, n, heading_deg % 360.0), replace(perf, turn_entry_lag_s=0.0), we, wn))


def _first_turn(a: Approach) -> tuple[int, float]:
    """The first turn of an approach: direction (+1 right, -1 left, 0 none) and angle (degrees)."""
    first, angle = a.path.air_path.word.turns[0], a.path.air_path.turn_angles_deg[0]
    if first is dubins.Turn.STRAIGHT or angle <= 0.0:
        return 0, 0.0
    return (1 if first is dubins.Turn.RIGHT else -1), angle


def hold_centre_deg(lat_deg: float, lon_deg: float, target_lat_deg: float, target_lon_deg: float,
                    clearance_m: float) -> tuple[float, float]:
    """Where a vehicle at (lat, lon) loiters while held before a task at the target: where it is, or, nearer the
    target than `clearance_m`, that far out on the line from the target through it (so its loiter circle
    stays clear of the target and a turn onto it fits at release)."""
    back = inverse_deg(target_lat_deg, target_lon_deg, lat_deg, lon_deg)
    if back.distance_m >= clearance_m:
        return lat_deg, lon_deg
    out = direct(GeoPoint(target_lat_deg, target_lon_deg), back.azimuth1_deg, clearance_m)
    return out.lat_deg, out.lon_deg


def hold_counter_clockwise(lat_deg: float, lon_deg: float, heading_deg: float, target_lat_deg: float,
                           target_lon_deg: float) -> bool:
    """Which way a vehicle at (lat, lon), nose on `heading_deg`, circles while held before a task at the target:
    away from it (counter-clockwise when the target lies to the right of the nose). Circling toward it, a T-6 held
    1.4 km out, inside its loiter circle, turned onto the target, flew over it and was released there, 64 s early."""
    bearing = inverse_deg(lat_deg, lon_deg, target_lat_deg, target_lon_deg).azimuth1_deg
    return (bearing - heading_deg) % 360.0 < 180.0


def straight_on(lat_deg: float, lon_deg: float, heading_deg: float, perf: LegPerformance, time_s: float,
                wind_speed_m_s: float = 0.0, wind_from_deg: float = 0.0) -> tuple[GeoPoint, GeoPoint]:
    """Where an aircraft holding its ground track (nose on `heading_deg`, at `perf`'s airspeed) is after
    `time_s`, and a point an hour on along that track to send it toward meanwhile (a GUIDED go-to): the
    predictable way to spend a replanning, whose table starts where the straight ends."""
    we, wn = dubins.wind_vector_m_s(wind_speed_m_s, wind_from_deg)
    ge, gn = ground_velocity(heading_deg, perf.tas_m_s, we, wn)
    frame = LocalFrame(GeoPoint(lat_deg, lon_deg))
    return frame.from_enu(ge * time_s, gn * time_s), frame.from_enu(ge * (time_s + 3600.0), gn * (time_s + 3600.0))
