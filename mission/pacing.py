"""Pacing and holds: each vehicle paced to its plan's times, held before a task it would reach too early."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from dynamics.geodesy import GeoPoint, inverse_deg
from dynamics.in_flight import hold_centre_deg, hold_counter_clockwise, time_to_point_s
from dynamics.task_geometry import ACCEPTANCE_RADIUS_M, LegPerformance, altitude_time_s, over_height_change
from logs.topics import TaskEvent, TaskEventKind
from mission.dispatch import CommandError, DispatchError, Dispatcher
from mission.items import MavFrame, MissionItem, RoleKind, VehicleMission
from planner.plan import FleetTask
from planner.vocabulary import Task

TASK_ORDER = tuple(Task)  # the tasks in their precedence order
#: A task held for another vehicle's is also aimed this fraction of its remaining time late: the model's
#: error on the way (a few per cent) is then taken by the pacing, not by a hold close in (a loiter there
#: turns the point inside its circle: a minute lost).
PACE_MARGIN_FRACTION = 0.02
#: A task is held when it would come before this fraction of the way from its window's lower end l to its
#: planned time. Small: a hold costs a loop where the loiter circle is wide (a T-6 held 1.5 km out to be 10 s
#: later flew its classify 30 s late); the release margin keeps the task clear of l.
EARLY_HOLD_FRACTION = 0.1
#: A hold ends once the vehicle, at its slowest, would be this much (plus PACE_MARGIN_FRACTION of what is left)
#: past the time it waits for.
RELEASE_MARGIN_S = 2.0
#: In its last seconds to an item a speed change no longer moves the arrival (0.6 m/s² for 3 s: under 0.1 s) and
#: may reach the autopilot past that item: one expended on its attack denies it (a c172p asked for 61.7 m/s 47 m out).
LAST_PACE_S = 3.0
HOLD_CLEARANCE_M = 200.0  # metres between a hold's loiter circle plus a turn and the target it holds before
#: The time constant (simulated seconds) of each vehicle's wind estimate.
WIND_ESTIMATE_TAU_S = 20.0
# how fast the aircraft slow down at constant height (JSBSim, cruise to floor: c172p and T-6 0.7, J3Cub 0.56)
DECEL_M_S2 = 0.6


@dataclass
class TaskStatus:
    """What happened to one (target, task): the plan for it and, once done, when and by whom."""

    planned: FleetTask | None
    done_time_s: float | None = None
    done_vehicle: str | None = None
    precedence_ok: bool | None = None
    separation_ok: bool | None = None
    dropped: bool = False


@dataclass(frozen=True)
class Hold:
    """One hold of a vehicle before a task (mission seconds)."""

    vehicle: str
    target: str
    task: Task
    start_s: float
    end_s: float | None
    reason: str


@dataclass
class VehicleTrack:
    name: str
    clock_zero_s: float | None = None  # the vehicle's own clock at mission time 0
    last_heard_wall_s: float = field(default_factory=time.monotonic)
    last_heard_time_s: float = 0.0
    lost: bool = False
    lost_reason: str = ""
    attacked: bool = False  # passed an attack item (also one another vehicle had flown first)
    expended: bool = False
    in_sink: bool = False
    holding: Hold | None = None
    commanded_airspeed_m_s: float | None = None  # None: cruise
    paced_wall_s: float = -math.inf  # when its pacing was last looked at
    wind_m_s: tuple[float, float] | None = None  # estimated (east, north), as an autopilot's wind estimate
    wind_time_s: float = -math.inf


def slowest_arrival_s(dist_m: float, airspeed_m_s: float, wind_m_s: float, floor_m_s: float, decel_m_s2: float) -> float:
    """Seconds to fly `dist_m` slowing down from `airspeed_m_s` to `floor_m_s` at `decel_m_s2` from now on,
    with `wind_m_s` added to the airspeed along the track (ground speed never below 1 m/s)."""
    g0 = max(1.0, airspeed_m_s + wind_m_s)
    gf = max(1.0, floor_m_s + wind_m_s)
    if g0 <= gf:
        return dist_m / g0
    tau_s = (g0 - gf) / decel_m_s2
    slowing_m = 0.5 * (g0 + gf) * tau_s
    if dist_m >= slowing_m:
        return tau_s + (dist_m - slowing_m) / gf
    return (g0 - math.sqrt(max(0.0, g0 * g0 - 2.0 * decel_m_s2 * dist_m))) / decel_m_s2


def may_hold(path_m: float) -> bool:
    """Whether a vehicle `path_m` from its task may be held (for a predecessor or for its window): not inside the
    acceptance radius, where the task is being done (a loiter there turns the point inside its circle and loops back)."""
    return path_m > ACCEPTANCE_RADIUS_M


def estimate_wind(track: VehicleTrack, st: Any, now_s: float) -> None:
    """The wind a vehicle meets: ground velocity less air velocity (airspeed along the nose), smoothed over
    WIND_ESTIMATE_TAU_S of its time (gusts average out; the forecast is only the mean of a spread)."""
    ge, gn = st.ground_velocity_m_s
    if not all(math.isfinite(x) for x in (ge, gn, st.airspeed_m_s, st.heading_deg)) or st.airspeed_m_s < 1.0:
        return
    h = math.radians(st.heading_deg)
    we, wn = ge - st.airspeed_m_s * math.sin(h), gn - st.airspeed_m_s * math.cos(h)
    if track.wind_m_s is None:
        track.wind_m_s, track.wind_time_s = (we, wn), now_s
        return
    a = min(1.0, max(0.0, now_s - track.wind_time_s) / WIND_ESTIMATE_TAU_S)
    track.wind_m_s = (track.wind_m_s[0] + a * (we - track.wind_m_s[0]), track.wind_m_s[1] + a * (wn - track.wind_m_s[1]))
    track.wind_time_s = now_s


def heading_for(st: Any, item: MissionItem, within_deg: float = 20.0) -> bool:
    """True when the vehicle's nose points at the item (no real turn left on the way)."""
    if not math.isfinite(st.heading_deg):
        return False
    bearing = inverse_deg(st.lat_deg, st.lon_deg, item.lat_deg, item.lon_deg).azimuth1_deg
    return abs((bearing - st.heading_deg + 180.0) % 360.0 - 180.0) <= within_deg


def item_alt_m(mission: VehicleMission, item: MissionItem) -> float:
    relative = item.frame in (MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT)
    return float(item.z) + (mission.home_alt_m if relative else 0.0)


def paced_airspeed_m_s(now_s: float, remaining_s: float, airspeed_m_s: float, target_s: float | None) -> float | None:
    """The airspeed that reaches the item `remaining_s` ahead at `airspeed_m_s` at `target_s` (None: no time to keep).

    The air path is about the same at any airspeed, so its time scales inversely with it; `Pacer.pace`
    clips to the vehicle's range, so one that cannot be on time is as near as it can be."""
    if target_s is None:
        return None
    slack_s = target_s - now_s
    if slack_s <= 0.0:
        return math.inf
    return airspeed_m_s * remaining_s / slack_s


@dataclass(frozen=True)
class PaceLimits:
    """What pacing and holds go by: the separation, per vehicle its cruise, floor and top airspeeds, how near a
    target a hold may begin and the performance its paths were planned with, the forecast wind (speed, from), the
    pace and guard margins (seconds) and how fast the aircraft slow down."""

    separation_s: float
    cruise_m_s: Mapping[str, float]
    min_airspeed_m_s: Mapping[str, float]
    max_airspeed_m_s: Mapping[str, float]
    hold_distance_m: Mapping[str, float]
    performance: Mapping[str, LegPerformance]
    wind: tuple[float, float] = (0.0, 0.0)
    pace_margin_s: float = 1.0
    guard_margin_s: float = 0.0
    decel_m_s2: float = DECEL_M_S2


class Pacer:
    """Paces each live vehicle to the time its plan has it at the item it flies to, and holds it before a task it
    would reach too early: before another vehicle's predecessor task plus the separation, or before its window.
    Reads the executive's task book (`status`), tracks and missions; owns the holds."""

    def __init__(
        self,
        dispatcher: Dispatcher,
        tracks: Mapping[str, VehicleTrack],
        status: Mapping[tuple[str, Task], TaskStatus],
        missions: Mapping[str, VehicleMission],
        targets: Mapping[str, tuple[float, float, float]],
        plan_clock_s: Mapping[str, float],
        vehicle_time_s: Callable[[str], float | None],
        now_s: Callable[[], float],
        on_task: Callable[[TaskEvent], None],
        on_log: Callable[[str, str, float], None],
        limits: PaceLimits,
    ):
        self.dispatcher = dispatcher
        self.tracks, self.status, self.missions, self.targets = tracks, status, missions, targets
        self.plan_clock_s = plan_clock_s
        self._vehicle_time_s, self._now_s = vehicle_time_s, now_s
        self._on_task, self._on_log = on_task, on_log
        self.separation_s = limits.separation_s
        # per vehicle: the performance its paths were planned with, and the forecast wind: what is left
        # of a leg is timed with them (`in_flight.time_to_point_s`)
        self.performance, self.wind = limits.performance, limits.wind
        # per vehicle: how near the target a hold may begin (its loiter circle must not reach the target)
        self.hold_distance_m = limits.hold_distance_m
        self.cruise_m_s, self.min_airspeed_m_s = limits.cruise_m_s, limits.min_airspeed_m_s
        self.max_airspeed_m_s = limits.max_airspeed_m_s  # default: cruise (no catching up)
        self.pace_margin_s, self.guard_margin_s, self.decel_m_s2 = limits.pace_margin_s, limits.guard_margin_s, limits.decel_m_s2
        self.holds: list[Hold] = []

    def ready_s(self, vehicle: str, target: str, task: Task, depth: int = 0) -> tuple[bool, float | None]:
        """(another vehicle's task must precede this one, the earliest mission time this one may happen).

        Once the predecessor is done: its time plus the separation. Before: its predicted time plus the
        separation, never earlier than its vehicle's clock (as last heard) plus the separation (so a vehicle can
        never reach a task whose predecessor is not done). None when nothing can be predicted (its vehicle is
        lost). The predecessor's clock, not this vehicle's: a link read later than the others says only that the
        predecessor was not done when last heard (seed 28 of a loaded sitting: a T-6 held 500 m out for a 0.2 s
        "deficit" because an attack done 1.6 s before was not read yet, looped and came 148 s late)."""
        k = TASK_ORDER.index(task)
        if k == 0:
            return False, None
        prev = self.status.get((target, TASK_ORDER[k - 1]))
        if prev is None or prev.dropped:
            return False, None
        if prev.done_time_s is not None:
            if prev.done_vehicle == vehicle:
                return False, None  # own turnaround: ordered by construction
            return True, prev.done_time_s + self.separation_s
        who = prev.planned.vehicle if prev.planned else None
        if who == vehicle:
            return False, None
        if who is None or who not in self.tracks or self.tracks[who].lost:
            return True, None
        predicted = self._predict_s(who, target, TASK_ORDER[k - 1], depth)
        heard_s = self._vehicle_time_s(who)
        if predicted is None:
            return True, None
        return True, max(predicted, heard_s or 0.0) + self.separation_s

    def _predict_s(self, vehicle: str, target: str, task: Task, depth: int) -> float | None:
        """When `vehicle` will do `task` at `target`: now + the model's time for the rest of its way there at the
        airspeed it flies (no earlier than the ready time of the task it holds for, nor than the plan)."""
        st = self.dispatcher.state(vehicle)
        m = self.missions.get(vehicle)
        now = self._vehicle_time_s(vehicle)
        st_task = self.status.get((target, task))
        planned = st_task.planned.planned_time_s if st_task and st_task.planned else None
        if m is None or now is None or not (0 <= st.current_seq < len(m.roles)) or not math.isfinite(st.lat_deg):
            return planned
        seq = next((i for i, r in enumerate(m.roles) if r.kind is RoleKind.TASK and r.target == target and r.task == task), None)
        if seq is None or seq < st.current_seq:
            return planned
        cur, item = m.roles[st.current_seq], m.items[st.current_seq]
        remaining = self._remaining_s(vehicle, st, item) if cur.flown_time_s is not None else None
        if seq == st.current_seq and inverse_deg(st.lat_deg, st.lon_deg, item.lat_deg, item.lon_deg).distance_m < 3.0 * ACCEPTANCE_RADIUS_M:
            # at the point, its done on the way (telemetry lags): not the loop back the model times from past it
            remaining = 0.0
        flown = m.roles[seq].flown_time_s
        if remaining is None or flown is None:
            return planned
        # the model's time from the item it flies to on to the task, after what is left of the way to that item
        to_task_s = remaining + flown - cur.flown_time_s  # type: ignore[operator]
        # paced to its planned time, it is not early on it
        eta = max(now + to_task_s, -math.inf if planned is None else planned)
        if depth < 4 and cur.kind is RoleKind.TASK and cur.target is not None and cur.task is not None:
            blocked, ready = self.ready_s(vehicle, cur.target, cur.task, depth + 1)
            if blocked and ready is None:
                return None
            if blocked and ready is not None:
                eta += max(0.0, ready - (now + remaining))
        return eta

    def _airspeed_m_s(self, name: str) -> float | None:
        """The airspeed vehicle `name` was last told to fly (its cruise until paced)."""
        track = self.tracks.get(name)
        if track is not None and track.commanded_airspeed_m_s is not None:
            return track.commanded_airspeed_m_s
        return self.cruise_m_s.get(name)

    def _remaining_s(self, name: str, st: Any, item: MissionItem, command_m_s: float | None = None) -> float | None:
        """Model seconds from where vehicle `name` is to the acceptance of `item` (None: unknown), at the airspeed
        it was told to fly (or `command_m_s`) and with the turns that airspeed gives (`LegPerformance.paced`: a
        slowed aircraft keeps its cruise turn radius, a faster one turns wider), in the wind the vehicle meets (its
        estimate, once there is one), not the forecast's."""
        perf = self.performance.get(name)
        if perf is None or not math.isfinite(st.heading_deg):
            return None
        airspeed = command_m_s if command_m_s is not None else self._airspeed_m_s(name)
        if airspeed is not None and airspeed > 0.0:
            perf = perf.paced(airspeed)
        wind = self.wind
        est = self.tracks[name].wind_m_s if name in self.tracks else None
        if est is not None:
            wind = (math.hypot(*est), math.degrees(math.atan2(-est[0], -est[1])) % 360.0)
        point = GeoPoint(item.lat_deg, item.lon_deg)
        mission = self.missions.get(name)
        if mission is not None and math.isfinite(st.alt_m):  # a climb or descent left flies at its own airspeed
            level = perf
            perf = over_height_change(perf, st.alt_m, item_alt_m(mission, item), lambda: time_to_point_s(
                st.lat_deg, st.lon_deg, st.heading_deg, point, level, *wind, roll_deg=st.roll_deg),
                st.climb_m_s if math.isfinite(st.climb_m_s) else 0.0)
        return time_to_point_s(st.lat_deg, st.lon_deg, st.heading_deg, point, perf, *wind, roll_deg=st.roll_deg)

    def look(self, name: str) -> None:
        """Pace vehicle `name` to the planned time of the item it flies to, and hold it before a task whose
        predecessor (another vehicle's) it would otherwise reach too early, or that it would reach before its
        window even at its slowest."""
        st = self.dispatcher.state(name)
        mission = self.missions.get(name)
        track = self.tracks[name]
        if mission is None or st.current_seq < 0 or st.current_seq >= len(mission.roles) or math.isnan(st.lat_deg):
            return
        seq = st.current_seq
        role = mission.roles[seq]
        now = self._vehicle_time_s(name)
        if now is not None:
            estimate_wind(track, st, now)
        item = mission.items[seq]
        remaining = self._remaining_s(name, st, item) if role.planned_time_s is not None else None
        hold = track.holding
        if hold is not None and now is not None and (remaining is None or (role.target, role.task) != (hold.target, hold.task)):
            # a hold is for one task: a vehicle past it (its hold came late, on a link read behind the vehicle, and
            # put it in GUIDED on a later leg) goes back to its mission at once, not on that later task's judgement
            self._release(name, track, now, "item changed")
        if remaining is None or now is None:
            if role.kind is not RoleKind.TERMINATE:  # a terminating autopilot takes no commands (ArduPilot denies them)
                self.pace(name, track, None)
            return
        cruise = self.cruise_m_s.get(name, st.airspeed_m_s)
        is_task = role.kind is RoleKind.TASK and role.target in self.targets and role.task is not None
        planned = self.status.get((role.target, role.task)) if is_task else None
        window_floor_s = None  # a task of its own: the time before which it would be too early for its window
        if is_task:
            mine = planned is not None and planned.planned is not None and planned.planned.vehicle == name
            schedule_s = planned.planned.planned_time_s if mine else None  # type: ignore[union-attr]
            if mine:
                low_s = planned.planned.planned_s[0]  # type: ignore[union-attr]
                window_floor_s = low_s + EARLY_HOLD_FRACTION * max(0.0, schedule_s - low_s)  # type: ignore[operator]
        else:
            schedule_s = role.planned_time_s + self.plan_clock_s.get(name, 0.0)
        blocked, ready_s = self.ready_s(name, role.target, role.task) if is_task else (False, None)
        if blocked and ready_s is not None:
            schedule_s = max(ready_s + self.pace_margin_s + PACE_MARGIN_FRACTION * remaining,
                             -math.inf if schedule_s is None else schedule_s)
        # the height change the path was planned for must still fit: never faster than what leaves the
        # remaining climb or descent its time; no faster than cruise before the last point of a leg
        top = self.max_airspeed_m_s.get(name, cruise)
        flying = self._airspeed_m_s(name) or cruise  # what `remaining` is timed at
        if not is_task or not heading_for(st, item):
            # faster than cruise only on the final straight: a faster turn is a wider one (radius ~ v²),
            # which the path was not planned for
            top = min(top, cruise)
        elif math.isfinite(st.alt_m):
            need_s = altitude_time_s(self.performance[name], st.alt_m, item_alt_m(mission, item),
                                     st.climb_m_s if math.isfinite(st.climb_m_s) else 0.0)
            if need_s > 0.0:
                top = min(top, max(cruise, flying * remaining / need_s))
        airspeed = paced_airspeed_m_s(now, remaining, flying, schedule_s)
        if track.holding is None and remaining >= LAST_PACE_S:
            self.pace(name, track, None if airspeed is None else min(top, airspeed))
        if not is_task or not (blocked or window_floor_s is not None):
            if track.holding is not None:
                self._release(name, track, now, "nothing to wait for")
            return
        # the guard: a vehicle that would arrive before the ready time even slowing down to its floor
        # from now on is held. The ready time is never less than now + separation while the
        # predecessor is not done, so a vehicle cannot reach a task before its predecessor. A task that
        # waits for nothing but its own window is held the same way when it would come before the window:
        # an aircraft that cannot be slowed enough (an x8 descending in turbulence glides faster than asked
        # at idle) loiters rather than flies its task early, and high.
        gs = st.groundspeed_m_s if math.isfinite(st.groundspeed_m_s) and st.groundspeed_m_s > 1.0 else cruise
        air = st.airspeed_m_s if math.isfinite(st.airspeed_m_s) and st.airspeed_m_s > 1.0 else gs
        # the way left, in metres over the ground: `remaining` is timed at the airspeed asked for, not the one flown
        path_m = remaining * max(1.0, flying + gs - air)
        floor = self.min_airspeed_m_s.get(name, air)
        earliest_s = now + slowest_arrival_s(path_m, air, gs - air, floor, self.decel_m_s2)
        # That bounds the arrival from below, as a predecessor's hold needs (before it, a task is a precedence
        # break). The window is only a goal, and a hold for it costs a loop: it is judged on the way the aircraft
        # will fly, which, still faster than asked, turns on the wider circle of the speed it has (it slows down
        # slower than it turns). A c172p reversing after its classify, slowed to 35 m/s from 49, was timed 1.7 km
        # from its attack on the 35 m/s circle, held for a 4 s "deficit" and flew 2.9 km: 10 s late.
        likely_s = earliest_s
        perf = self.performance.get(name)
        if perf is not None and air > flying + 1.0:
            as_flown_s = self._remaining_s(name, st, item, command_m_s=air / perf.airspeed_ratio)
            if as_flown_s is not None and as_flown_s * gs > path_m:
                likely_s = now + slowest_arrival_s(as_flown_s * gs, air, gs - air, floor, self.decel_m_s2)
        # a held vehicle is released with a margin, so that it can still be paced (to the predecessor's time plus
        # the pace margins) and a wobble of its estimate does not hold it again close in, where a loiter makes
        # it miss the point and loop (a T-6 held 700 m out: 140 s late)
        margin_s = RELEASE_MARGIN_S + PACE_MARGIN_FRACTION * remaining if track.holding is not None else 0.0
        # ... and only once it would come in time at the middle of its pacing range, not only at its floor: the rest
        # of the range absorbs the predecessor's later slips. Released when only the floor made it, a T-6 had no
        # slowing left when its predecessor slipped 3 s more, was held again 1.1 km out and looped (+74 s).
        arrival_s = earliest_s
        if track.holding is not None:
            reserve = 0.5 * (floor + cruise)
            arrival_s = now + slowest_arrival_s(path_m, max(air, reserve), gs - air, reserve, self.decel_m_s2)
        early_for_predecessor = blocked and (ready_s is None or arrival_s < ready_s + self.guard_margin_s + margin_s)
        early_for_window = window_floor_s is not None and likely_s < window_floor_s + margin_s
        early = early_for_predecessor or early_for_window
        if track.holding is None and early and may_hold(path_m) and path_m <= self.hold_distance_m.get(name, 1500.0):
            if not early_for_predecessor:
                why = f"ahead of its window: earliest arrival {likely_s:.1f} s, window {window_floor_s:.1f} s on, {path_m:.0f} m out"
            elif ready_s is None:
                why = f"waiting for the {TASK_ORDER[TASK_ORDER.index(role.task) - 1]} of {role.target}"
            else:
                why = f"waiting for {ready_s:.1f} s (predecessor + separation); earliest arrival {earliest_s:.1f} s, {path_m:.0f} m out"
            # clear of the target by the loiter circle, a turn and a margin (a T-6 held 1.9 km out, nose away, on
            # its 1.4 km circle passed 600 m from the target and looped at release: +63 s)
            clearance_m = HOLD_CLEARANCE_M + (perf.loiter_radius_m + perf.turn_radius_m if perf is not None else 0.0)
            lat, lon = hold_centre_deg(st.lat_deg, st.lon_deg, item.lat_deg, item.lon_deg, clearance_m)
            ccw = hold_counter_clockwise(st.lat_deg, st.lon_deg, st.heading_deg, item.lat_deg, item.lon_deg)
            try:
                # a GUIDED loiter at the task's altitude (a LOITER would hold the altitude it has: an aircraft held
                # on its way down would come to its task high)
                self.dispatcher.reposition(name, lat, lon, item_alt_m(mission, item), counter_clockwise=ccw)
            except (CommandError, DispatchError) as exc:
                self._on_log("error", f"{name}: cannot hold before {role.task} of {role.target}: {exc}", now)
                return
            track.holding = Hold(name, role.target, role.task, now, None, why)
            self._on_log("info", f"{name} holds before {role.task} of {role.target}: {why}", now)
            self._on_task(TaskEvent(now, TaskEventKind.HOLD, role.target, role.task, name, note=why))
        elif track.holding is not None and not early:
            self._release(name, track, now, "released")

    def pace(self, name: str, track: VehicleTrack, airspeed_m_s: float | None) -> None:
        """Command `airspeed_m_s` (None: back to cruise), clipped to [min, max], when it differs enough."""
        cruise = self.cruise_m_s.get(name)
        if cruise is None:
            return
        floor = self.min_airspeed_m_s.get(name, 0.7 * cruise)
        top = self.max_airspeed_m_s.get(name, cruise)
        wanted = cruise if airspeed_m_s is None else min(top, max(floor, airspeed_m_s))
        current = cruise if track.commanded_airspeed_m_s is None else track.commanded_airspeed_m_s
        if abs(wanted - current) < 1.0:
            return
        try:
            self.dispatcher.change_speed(name, wanted)
        except (CommandError, DispatchError) as exc:
            self._on_log("error", f"{name}: DO_CHANGE_SPEED {wanted:.1f} m/s refused: {exc}", self._now_s())
            return
        track.commanded_airspeed_m_s = None if abs(wanted - cruise) < 1e-6 else wanted

    def _release(self, name: str, track: VehicleTrack, now_s: float, why: str) -> None:
        try:
            self.dispatcher.set_mode(name, "AUTO")
        except (CommandError, DispatchError) as exc:
            self._on_log("error", f"{name}: cannot release the hold: {exc}", now_s)
            return
        self.end_hold(track, now_s, why)

    def end_hold(self, track: VehicleTrack, now_s: float, why: str) -> None:
        hold = track.holding
        if hold is None:
            return
        done = Hold(hold.vehicle, hold.target, hold.task, hold.start_s, now_s, hold.reason)
        self.holds.append(done)
        track.holding = None
        self._on_log("info", f"{hold.vehicle} hold before {hold.task} of {hold.target} ended ({why}) after {now_s - hold.start_s:.1f} s", now_s)
