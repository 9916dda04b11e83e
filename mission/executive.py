"""The executive of `avops run`: follows task events, paces and holds vehicles that would be early, detects lost vehicles.

It sits on a `Dispatcher` (the MAVLink ground side) and never talks MAVLink itself; its `Pacer`
(mission.pacing) does the pacing and the holds, on the task book and tracks the executive keeps. Precedence is
held with ArduPilot's own means, so it works the same on `avops vehicle` and on a real autopilot.
Every vehicle is *paced* (DO_CHANGE_SPEED, between its floor and its top airspeed) to reach the item it
flies to at the time the plan has it there: a task at its plan time, any other point of the flight
geometry (a detour, an approach pass, a loop point) at the model's time. What is left of the way to it
is timed by the model from where the vehicle is (`in_flight.time_to_point_s`); a vehicle is never
paced faster than what leaves a remaining climb or descent its time. A task that another vehicle's
task on the same target must precede (classify → attack → verify, plus the separation) is aimed no
earlier than `pace_margin_s` (and PACE_MARGIN_FRACTION of the time still to fly) after the
predecessor's predicted time (the model's time for the rest of its vehicle's way there, never before
its planned time). If even slowing to the floor from now on (`slowest_arrival_s`) it would be early
for its predecessor, or for its own window (before EARLY_HOLD_FRACTION of the way from the window's
lower end to its planned time: an x8 gliding down in turbulence is faster than asked), it is *held*:
a GUIDED loiter where it is (at the task's altitude), once within `hold_distance_m` of the target,
and AUTO again (which resumes the same item) once, at its slowest, it would be RELEASE_MARGIN_S past
that time. While the predecessor is not done, the earliest allowed time is never less than now +
separation, so a vehicle cannot reach a task before its predecessor is done. A vehicle's own classify
→ attack turnaround is ordered by construction and needs no predecessor hold. While a replan is made
the executive is suspended (`suspend`): the fleet flies straight on at cruise.

A vehicle is lost when it is silent for 3 s of simulated time and at least 15 s of wall time (counted
from the mission epoch), when its link closes, or when it reports flight termination before its
attack. `step()` returns the vehicles newly lost; the caller (mission.run) replans and hands the
new plan to `set_plan`.

Mission time: each vehicle's mission time is its autopilot clock (`time_boot_ms`) minus that clock's
value at mission time 0 (`clock_zero_s`): 0 for `avops vehicle` processes that share the run's
epoch, the clock at takeoff (the dispatcher's CLOCK_START) for an autopilot that starts on the
ground. It does not restart on replans, unlike the dispatcher's per-upload clock.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping

from dynamics.task_geometry import ACCEPTANCE_RADIUS_M, ALT_TOLERANCE_M, Acceptance, LegPerformance
from logs.topics import TaskEvent, TaskEventKind
from mission.dispatch import DispatchError, Dispatcher, EventKind, VehicleEvent
from mission.items import MavCmd, RoleKind, VehicleMission
from mission.pacing import (DECEL_M_S2, TASK_ORDER, Hold, PaceLimits, Pacer, TaskStatus, VehicleTrack, item_alt_m,
                            slowest_arrival_s)
from planner.plan import FleetPlan
from planner.vocabulary import Task

__all__ = ["CATCH_UP_WALL_S", "DECEL_M_S2", "TASK_ORDER", "Executive", "Hold", "TaskStatus", "slowest_arrival_s", "task_record"]

# simulated seconds between two looks at a vehicle's pacing and holds
PACE_PERIOD_SIM_S = 0.5
# a replan's catch-up: wall seconds it may read for, and how far (simulated seconds) behind the time it reads up
# to a vehicle may still be (its telemetry comes every 0.25-1 s)
CATCH_UP_WALL_S = 2.0
CATCH_UP_SLACK_S = 1.5


def task_record(mission: VehicleMission | None, seq: int | None, alt_tolerance_m: float) -> dict[str, float]:
    """What /tasks records of the task at mission item `seq`, for the report to judge it by: its acceptance
    (the item's altitude AMSL, its radius, the vertical tolerance) and the altitude its leg starts from
    (the vehicle's previous task item, else the mission's start: `avops run` builds each mission from
    the vehicle's position then, its home). Empty when `seq` is no task item."""
    if mission is None or seq is None or not 0 <= seq < len(mission.roles) or mission.roles[seq].kind is not RoleKind.TASK:
        return {}

    def amsl_m(k: int) -> float:
        return item_alt_m(mission, mission.items[k])

    item = mission.items[seq]
    radius_m = float(item.param2) if item.command == MavCmd.NAV_WAYPOINT and item.param2 > 0 else ACCEPTANCE_RADIUS_M
    acceptance = Acceptance(alt_m=amsl_m(seq), radius_m=radius_m, alt_tolerance_m=alt_tolerance_m)
    previous = next((k for k in range(seq - 1, -1, -1) if mission.roles[k].kind is RoleKind.TASK), None)
    out = {"planned_alt_m": acceptance.alt_m, "acceptance_radius_m": acceptance.radius_m,
           "alt_tolerance_m": acceptance.alt_tolerance_m,
           "leg_start_alt_m": amsl_m(previous) if previous is not None else float(mission.home_alt_m)}
    if mission.roles[seq].model_leg_s is not None:
        out["model_leg_s"] = mission.roles[seq].model_leg_s  # the model's time of the leg, for model-against-flight checks
    return out


class Executive:
    """Runs a dispatched fleet to the end of its tasks: events, precedence holds, losses, replans."""

    def __init__(
        self,
        dispatcher: Dispatcher,
        missions: Mapping[str, VehicleMission],
        plan: FleetPlan,
        targets: Mapping[str, tuple[float, float, float]],
        separation_s: float,
        speedup: float,
        hold_distance_m: Mapping[str, float] | None = None,
        cruise_m_s: Mapping[str, float] | None = None,
        min_airspeed_m_s: Mapping[str, float] | None = None,
        max_airspeed_m_s: Mapping[str, float] | None = None,
        pace_margin_s: float = 1.0,
        guard_margin_s: float = 0.0,
        decel_m_s2: float = DECEL_M_S2,
        silence_sim_s: float = 3.0,
        silence_wall_s: float = 15.0,
        on_task: Callable[[TaskEvent], None] | None = None,
        on_log: Callable[[str, str, float], None] | None = None,
        alt_tolerance_m: float = ALT_TOLERANCE_M["none"],
        performance: Mapping[str, LegPerformance] | None = None,
        wind_speed_m_s: float = 0.0,
        wind_from_deg: float = 0.0,
    ):
        self.dispatcher = dispatcher
        self.plan_clock_s: dict[str, float] = {}
        self.alt_tolerance_m = alt_tolerance_m  # recorded with each done task (the scenario's turbulence)
        self.missions: dict[str, VehicleMission] = dict(missions)
        self.targets: dict[str, tuple[float, float, float]] = dict(targets)
        self.separation_s = separation_s
        self.speedup = speedup
        self.silence_sim_s = silence_sim_s
        self.silence_wall_s = silence_wall_s
        self.epoch_monotonic_s = time.monotonic()  # when mission time started to run (see start_clock)
        self._last_step_wall_s = self._listen_from_s = time.monotonic()
        self._suspended_until_s = -math.inf  # no pacing or holds before this mission time (see suspend)
        self._on_task = on_task or (lambda event: None)
        self._on_log = on_log or (lambda level, text, time_s: None)
        self.tracks: dict[str, VehicleTrack] = {name: VehicleTrack(name) for name in missions}
        self.status: dict[tuple[str, Task], TaskStatus] = {}
        self.pacer = Pacer(self.dispatcher, self.tracks, self.status, self.missions, self.targets, self.plan_clock_s,
                           self.vehicle_time_s, self.now_s, self._on_task, self._on_log, PaceLimits(
                               separation_s, dict(cruise_m_s or {}), dict(min_airspeed_m_s or {}),
                               dict(max_airspeed_m_s or {}), dict(hold_distance_m or {}), dict(performance or {}),
                               (wind_speed_m_s, wind_from_deg), pace_margin_s, guard_margin_s, decel_m_s2))
        self.holds = self.pacer.holds  # every hold that ended, in order
        self.replans = 0
        self.set_plan(plan, missions)

    # ------------------------------------------------------------------ plan in force

    def set_plan(self, plan: FleetPlan, missions: Mapping[str, VehicleMission]) -> None:
        """Adopt a (new) plan: its tasks replace the plan of every task not yet done. `missions` started at the
        plan's `clock_s` (their items' planned times count from it)."""
        self.missions.update(missions)
        for name in missions:
            self.plan_clock_s[name] = plan.clock_s
        for t in plan.tasks:
            key = (t.target, t.task)
            st = self.status.get(key)
            if st is None or (st.done_time_s is not None and not st.precedence_ok):
                # new, or flown before its predecessor and planned again: the next flight is the one that counts
                self.status[key] = TaskStatus(planned=t)
            elif st.done_time_s is None:
                st.planned = t
                st.dropped = False
        for name in missions:
            self.tracks.setdefault(name, VehicleTrack(name))
            track = self.tracks[name]
            track.in_sink = False
            if track.holding is not None:
                self.pacer.end_hold(track, self.now_s(), "new plan")

    def suspend(self, until_s: float) -> None:
        """Stop pacing and holding until mission time `until_s` (a replan flies the fleet straight on at cruise
        meanwhile): every live vehicle back to cruise, holds ended."""
        self._suspended_until_s = until_s
        now = self.now_s()
        for name in self.live_vehicles():
            track = self.tracks[name]
            if track.holding is not None:
                self.pacer.end_hold(track, now, "replanning")
            self.pacer.pace(name, track, None)

    def add_target(self, name: str, position: tuple[float, float, float]) -> None:
        """A new target appears: its three tasks are to be done (by the next plan)."""
        self.targets[name] = position
        for task in TASK_ORDER:
            self.status.setdefault((name, task), TaskStatus(planned=None))

    def drop(self, target: str, task: Task, reason: str) -> None:
        """Mark a task as one that cannot be done (no plan exists for it)."""
        st = self.status.setdefault((target, task), TaskStatus(planned=None))
        if st.done_time_s is None and not st.dropped:
            st.dropped = True
            now = self.now_s()
            self._on_task(TaskEvent(now, TaskEventKind.DROPPED, target, task,
                                    st.planned.vehicle if st.planned else "", note=reason))
            self._on_log("warning", f"{target} {task} cannot be done: {reason}", now)

    # ------------------------------------------------------------------ clocks

    def vehicle_time_s(self, name: str) -> float | None:
        """Vehicle `name`'s mission time (None before its clock started)."""
        zero = self.tracks[name].clock_zero_s
        st = self.dispatcher.state(name)
        if zero is None or not math.isfinite(st.vehicle_time_s):
            return None
        return st.vehicle_time_s - zero

    def now_s(self) -> float:
        """The mission clock: the latest mission time any live vehicle reports."""
        times = [t for n, tr in self.tracks.items() if not tr.lost for t in [self.vehicle_time_s(n)] if t is not None]
        return max(times) if times else 0.0

    def start_clock(self, epoch_monotonic_s: float) -> None:
        """Mission time starts to run at `epoch_monotonic_s` (time.monotonic()); silence is counted from then."""
        self.epoch_monotonic_s = epoch_monotonic_s

    def set_clock_zero(self, name: str, vehicle_time_s: float) -> None:
        """Vehicle `name`'s own clock reads `vehicle_time_s` at mission time 0."""
        self.tracks[name].clock_zero_s = vehicle_time_s

    # ------------------------------------------------------------------ state queries

    def live_vehicles(self) -> list[str]:
        """Vehicles neither lost nor expended."""
        return [n for n, t in self.tracks.items() if not t.lost and not t.expended]

    def pending(self) -> list[tuple[str, Task]]:
        """(target, task) pairs neither done nor dropped, in target then task order."""
        return [k for k, st in self.status.items() if st.done_time_s is None and not st.dropped]

    def finished(self) -> bool:
        """True when every task is done or dropped and every live vehicle has reached its mission's end."""
        if self.pending():
            return False
        return all(self.tracks[n].in_sink or self.tracks[n].expended for n in self.live_vehicles())

    # ------------------------------------------------------------------ the loop

    def step(self, timeout_s: float = 0.05, catch_up_to_s: float | None = None) -> list[str]:
        """Poll every link, handle events, holds and losses. Returns vehicles newly lost. With `catch_up_to_s`
        (a mission time) the links are read until every live vehicle has been heard at that time, for at most
        CATCH_UP_WALL_S: what a replan's decisions need (a vehicle killed or a task flown meanwhile)."""
        newly_lost: list[str] = []
        started = time.monotonic()
        if started - self._last_step_wall_s > 1.0:
            # we were not listening (a replan, a stalled machine): silence counts from now, not from then
            self._listen_from_s = started
        self._last_step_wall_s = started
        try:
            events = self.dispatcher.poll(timeout_s) if catch_up_to_s is None else self._catch_up(timeout_s, catch_up_to_s)
        except DispatchError as exc:
            # a link closed by its peer: the vehicle behind it is gone
            events = []
            name = next((n for n in self.live_vehicles() if str(exc).startswith(f"vehicle {n}:")), None)
            if name is not None and self._lose(name, f"link closed: {exc}"):
                newly_lost.append(name)
        for ev in events:
            newly_lost += self.handle(ev)
        wall = time.monotonic()
        silence_wall = max(self.silence_wall_s, self.silence_sim_s / self.speedup)
        for name in self.live_vehicles():
            # before the mission epoch simulated time stands still: silence counts from the epoch on
            quiet_s = wall - max(self.tracks[name].last_heard_wall_s, self.epoch_monotonic_s, self._listen_from_s)
            if quiet_s > silence_wall:
                if self._lose(name, f"silent for {quiet_s:.1f} s of wall time ({quiet_s * self.speedup:.0f} s simulated)"):
                    newly_lost.append(name)
        if self.now_s() >= self._suspended_until_s:
            for name in self.live_vehicles():
                # a few times a second of simulated time is all pacing needs; each look times the rest of a leg
                track = self.tracks[name]
                if wall - track.paced_wall_s >= PACE_PERIOD_SIM_S / self.speedup:
                    track.paced_wall_s = wall
                    self.pacer.look(name)
        return newly_lost

    def _catch_up(self, timeout_s: float, to_s: float) -> list[VehicleEvent]:
        """Poll until every live vehicle is heard at mission time `to_s` (less a telemetry period), a round
        brings none of the lagging ones further, or CATCH_UP_WALL_S pass. Reading a backlog until the links
        are empty never ends on a machine that reads slower than nine vehicles at speedup 20 send: a replan's
        catch-up took 28 s of wall time there, and its missions started 195 s late."""
        def lagging() -> dict[str, float]:
            times = {n: self.vehicle_time_s(n) for n in self.live_vehicles()}
            return {n: t for n, t in times.items() if t is not None and t < to_s - CATCH_UP_SLACK_S}
        deadline = time.monotonic() + CATCH_UP_WALL_S
        events = self.dispatcher.poll(timeout_s)
        behind = lagging()
        while behind and time.monotonic() < deadline:
            events += self.dispatcher.poll(0.01)
            now_behind = lagging()
            if now_behind == behind:
                break  # no lagging vehicle came any further: it is silent (or its process lags the clock)
            behind = now_behind
        return events

    def heard(self, name: str) -> None:
        """Note that vehicle `name` sent something (called from the link tap)."""
        track = self.tracks.get(name)
        if track is not None:
            track.last_heard_wall_s = time.monotonic()

    def handle(self, ev: VehicleEvent) -> list[str]:
        """Take in one event of the dispatcher, judged by the mission it came from; returns vehicles it lost."""
        newly_lost: list[str] = []
        track = self.tracks.get(ev.vehicle)
        if track is None or track.lost:
            return newly_lost
        when = self._event_time_s(ev)
        if ev.kind is EventKind.CLOCK_START and track.clock_zero_s is None and ev.vehicle_time_s is not None:
            track.clock_zero_s = ev.vehicle_time_s
        elif ev.kind is EventKind.TASK_DONE and ev.target is not None and ev.task is not None:
            self._task_done(ev.vehicle, ev.target, ev.task, when, ev)
        elif ev.kind is EventKind.EXPENDED:
            if track.attacked:
                track.expended = True
            elif self._lose(ev.vehicle, "flight terminated before its attack"):
                newly_lost.append(ev.vehicle)
        elif ev.kind is EventKind.LINK_LOST:
            if self._lose(ev.vehicle, ev.text or "link lost"):
                newly_lost.append(ev.vehicle)
        elif ev.kind is EventKind.IN_SINK:
            track.in_sink = True
        elif ev.kind is EventKind.TEXT and ev.text:
            self._on_log("info", f"{ev.vehicle}: {ev.text}", when)
        return newly_lost

    def _event_time_s(self, ev: VehicleEvent) -> float:
        zero = self.tracks[ev.vehicle].clock_zero_s
        if zero is None or ev.vehicle_time_s is None:
            return self.now_s()
        return ev.vehicle_time_s - zero

    def _task_done(self, vehicle: str, target: str, task: Task, when_s: float, ev: VehicleEvent) -> None:
        st = self.status.setdefault((target, task), TaskStatus(planned=None))
        mission = ev.mission or self.missions.get(vehicle)
        if task is Task.ATTACK:  # spent on an attack, also on one another vehicle flew first: its termination is no loss
            track = self.tracks[vehicle]
            track.attacked, track.expended = True, track.expended or (mission is not None and mission.attack_end.value == "loiter")
        if st.done_time_s is not None:
            return
        st.done_time_s = when_s
        st.done_vehicle = vehicle
        k = TASK_ORDER.index(task)
        self._judge_order(target, k)
        if k + 1 < len(TASK_ORDER) and self.status.get((target, TASK_ORDER[k + 1]), TaskStatus(None)).done_time_s is not None:
            self._judge_order(target, k + 1)  # its successor was read first (a busy machine): judged again by the clocks
        planned = st.planned
        where = (dict(lat_deg=ev.lat_deg, lon_deg=ev.lon_deg, alt_m=ev.alt_m)
                 if ev.lat_deg is not None and ev.lon_deg is not None and ev.alt_m is not None else {})
        self._on_task(TaskEvent(
            when_s, TaskEventKind.DONE, target, task, vehicle,
            planned_time_s=planned.planned_time_s if planned else None, planned_s=planned.planned_s if planned else None,
            executed_s=when_s, precedence_ok=st.precedence_ok, separation_ok=st.separation_ok,
            note=f"planned for {planned.vehicle}" if planned is not None and planned.vehicle != vehicle else None,
            **where, **task_record(mission, ev.seq, self.alt_tolerance_m)))

    def _judge_order(self, target: str, k: int) -> None:
        """Precedence and separation of done task TASK_ORDER[k] at `target`, from the done times known now."""
        st = self.status[(target, TASK_ORDER[k])]
        prev = self.status.get((target, TASK_ORDER[k - 1])) if k > 0 else None
        assert st.done_time_s is not None
        if prev is None:
            st.precedence_ok = st.separation_ok = True
        elif prev.done_time_s is None:
            st.precedence_ok = st.separation_ok = False
        else:
            st.precedence_ok = prev.done_time_s <= st.done_time_s
            # the turnaround of one vehicle is ordered by construction: it carries no separation
            st.separation_ok = prev.done_vehicle == st.done_vehicle or prev.done_time_s + self.separation_s <= st.done_time_s + 1e-6

    def _lose(self, name: str, reason: str) -> bool:
        track = self.tracks[name]
        if track.lost:
            return False
        track.lost = True
        track.lost_reason = reason
        self.dispatcher.disconnect(name)
        if track.holding is not None:
            self.pacer.end_hold(track, self.now_s(), "vehicle lost")
        self._on_log("warning", f"{name} lost: {reason}", self.now_s())
        return True

    def mark_lost(self, name: str, reason: str) -> bool:
        """Declare vehicle `name` lost (a scenario event, a killed process); True when it was live."""
        return self._lose(name, reason)
