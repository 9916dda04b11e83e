"""A leg flown in JSBSim by the guidance along the model's waypoints: the `simulate` method's time."""

from __future__ import annotations

import logging
import math

from dynamics import aircraft as registry
from dynamics import dubins
from dynamics.errors import DynamicsError
from dynamics.fdm import Atmosphere, Fdm, Turbulence
from dynamics.geodesy import GeoPoint, LocalFrame, direct, inverse
from dynamics.guidance import Pilot
from dynamics.legs import Leg, LegTime, leg_pose, plan_leg, wrap_deg
from dynamics.task_geometry import (ACCEPTANCE_RADIUS_M, SMALL_TURN_DEG, LegPerformance, PointKind, alt_tolerance_m,
                                    direct_approach, leg_path)

log = logging.getLogger(__name__)

#: Length of the straight approach that settles a simulated aircraft before the node.
APPROACH_M = 800.0


def _air_course_deg(heading_deg: float, v: float, we: float, wn: float) -> float:
    th = math.radians(90.0 - heading_deg)
    return math.degrees(math.atan2(v * math.cos(th) + we, v * math.sin(th) + wn)) % 360.0


def simulate_leg_time(leg: Leg, perf: LegPerformance) -> LegTime:
    """Fly a leg's waypoints (`plan_leg` with `perf`) in JSBSim with the guidance; the time to the task's acceptance.

    The waypoints are the model's; the flight is JSBSim's. Each waypoint is flown to from the state
    where the last one was accepted: the turn planned from there (bank-limited heading hold in the
    planned direction), then leg following to the point, until it comes within the acceptance
    radius or crosses the line through it square to the leg. The task counts when accepted within
    the vertical tolerance of the task altitude; a pass off height flies the loop back again."""
    ac = registry.jsbsim_aircraft(leg.aircraft)  # an autopilot's entry has no JSBSim model: exit 2 with the reason
    v = perf.command_tas_m_s  # JSBSim is told the cruise command; in turbulence it makes good perf.tas_m_s
    frame = LocalFrame(leg.target)
    _, we, wn = leg_pose(leg)
    node = leg.start
    # approach: a straight whose ground course is that of the wanted heading in this wind
    course = _air_course_deg(leg.heading_deg, v, we, wn)
    back = direct(node, course + 180.0, APPROACH_M)
    fdm = Fdm(ac.model)
    fdm.set_atmosphere(Atmosphere(leg.wind_speed_m_s, leg.wind_from_deg, Turbulence.parse(leg.turbulence), leg.seed))
    fdm.start_trimmed(back, leg.heading_deg, v, gear_up=ac.gear_up)
    pilot = Pilot(fdm, ac.guidance)
    period = 1.0 / ac.guidance.rate_hz
    pilot.fly_leg(back, node, alt_m=leg.start.alt_m, airspeed_m_s=v)
    t0 = pilot.run_until_leg_done(max_duration_s=4.0 * APPROACH_M / v + 60.0).event_time_s
    task_alt = leg.target.alt_m
    planned = plan_leg(leg, perf)
    points = list(planned.points)
    words: list[str] = []
    passes = 0
    k = 0
    while True:
        pt = points[k]
        goal = frame.from_enu(pt.east_m, pt.north_m).with_alt(task_alt)
        s = pilot.status()
        e, n = frame.to_enu_deg(s.lat_deg, s.lon_deg)
        a = direct_approach(dubins.Pose(e - pt.east_m, n - pt.north_m, s.heading_deg), planned.perf, we, wn)
        words.append(a.path.air_path.word.value)
        path = a.path.air_path
        first = path.word.turns[0]
        if first is not dubins.Turn.STRAIGHT and path.turn_angles_deg[0] >= SMALL_TURN_DEG:
            end_heading = path.pose_at(path.segments_m[0]).heading_deg
            _turn_to(pilot, fdm, period, -1.0 if first is dubins.Turn.LEFT else 1.0, path.turn_angles_deg[0], end_heading, task_alt, v)
        pilot.fly_leg(None, goal, alt_m=task_alt, airspeed_m_s=v)
        done = pilot.step_until(lambda st: st.leg_done or inverse(GeoPoint(st.lat_deg, st.lon_deg), goal).distance_m <= ACCEPTANCE_RADIUS_M,
                                max_duration_s=4.0 * (a.time_s + 60.0))
        if pt.kind is not PointKind.TASK and pt.kind is not PointKind.APPROACH:
            k += 1
            continue
        passes += 1
        if pt.kind is PointKind.TASK and abs(done.alt_m - task_alt) <= alt_tolerance_m(leg.turbulence):
            return LegTime(done.time_s - t0, done.heading_deg, passes, "+".join(words))
        if passes >= planned.passes + 3:
            raise DynamicsError(
                f"{leg.aircraft}: {leg.task.label} leg not at {task_alt:.0f} m after {passes} passes (at {done.alt_m:.0f} m)"
            )
        if pt.kind is PointKind.TASK:
            # off height where the plan had it on: the loop back once more, planned from here
            log.debug("pass %d at %.0f m, %.0f m off the task altitude: looping back", passes, done.alt_m, done.alt_m - task_alt)
            ee, nn = frame.to_enu_deg(done.lat_deg, done.lon_deg)
            extra = leg_path(dubins.Pose(ee, nn, done.heading_deg), done.alt_m, task_alt, perf, we, wn, turnaround=True)
            points = points[: k + 1] + list(extra.points)
        k += 1


def _turn_to(pilot: Pilot, fdm: Fdm, period_s: float, sign: float, arc_deg: float, end_heading_deg: float, alt_m: float,
             v: float) -> None:
    """Turn `arc_deg` in direction `sign` (+1 right) by heading hold, until within SMALL_TURN_DEG of the end."""
    turned = 0.0
    prev = math.degrees(fdm.heading_rad)
    # beyond 170 deg to go the heading hold would take the short way round: lead it in steps
    while arc_deg - turned > 170.0:
        pilot.fly_heading(prev + sign * 120.0, alt_m=alt_m, airspeed_m_s=v)
        pilot.step(period_s)
        h = math.degrees(fdm.heading_rad)
        turned += sign * wrap_deg(h - prev)
        prev = h
    pilot.fly_heading(end_heading_deg, alt_m=alt_m, airspeed_m_s=v)
    if abs(wrap_deg(math.degrees(fdm.heading_rad) - end_heading_deg)) > SMALL_TURN_DEG:
        pilot.step_until(lambda st: abs(wrap_deg(st.heading_deg - end_heading_deg)) <= SMALL_TURN_DEG, max_duration_s=600.0)
