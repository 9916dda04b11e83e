"""Task events: their typed form, the stream the ground side emits them on, and their inference from mission progress."""

from __future__ import annotations

import enum
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

from dynamics.geodesy import inverse_deg
from dynamics.task_geometry import Acceptance, alt_tolerance_m
from mission.ground.state import GroundVehicle
from mission.items import ItemRole, MavCmd, MavFrame, RoleKind, VehicleMission
from planner.vocabulary import Task


class EventKind(str, enum.Enum):
    """What a VehicleEvent reports."""

    CONNECTED = "connected"
    UPLOADED = "uploaded"
    STARTED = "started"  # mission started (the clock starts here for airborne vehicles)
    CLOCK_START = "clock_start"  # mission clock zero: airborne at the source
    ITEM_PASSED = "item_passed"  # an item is done (MISSION_ITEM_REACHED or the current item moved past it)
    ITEM_CURRENT = "item_current"  # the autopilot's current item changed
    ARRIVED = "arrived"  # at an endless loiter (sink or attack loiter): within its radius
    TASK_DONE = "task_done"
    EXPENDED = "expended"
    IN_SINK = "in_sink"
    MODE = "mode"
    ARMED = "armed"
    DISARMED = "disarmed"
    TEXT = "text"  # STATUSTEXT
    LINK_LOST = "link_lost"  # the link closed, or no HEARTBEAT for `DispatchTimeouts.link_lost_s`
    LINK_REGAINED = "link_regained"


@dataclass(frozen=True)
class VehicleEvent:
    """One thing that happened to a vehicle, with the mission clock (`time_s`) and the autopilot clock."""

    vehicle: str
    kind: EventKind
    time_s: float | None
    vehicle_time_s: float | None
    wall_time_s: float
    seq: int | None = None
    target: str | None = None
    task: Task | None = None
    planned_time_s: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None
    text: str = ""
    # the mission in force on the vehicle when this happened: an event read after a replan's new mission was
    # sent (a busy machine reads late) is about the mission it came from, and is judged by that one
    mission: VehicleMission | None = field(default=None, repr=False, compare=False)

    def to_json(self) -> dict[str, Any]:
        """The event's JSON form (`avops dispatch --json`): its fields, the kind and the task by name, without the
        mission."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "mission"}
        return {**out, "kind": self.kind.value, "task": None if self.task is None else self.task.label}


class EventStream:
    """The events of every vehicle, in the order they happened: kept until taken, and told to subscribers at once."""

    def __init__(self) -> None:
        self._events: deque[VehicleEvent] = deque()
        self._listeners: list[Callable[[VehicleEvent], None]] = []

    def subscribe(self, callback: Callable[[VehicleEvent], None]) -> None:
        """Call `callback(event)` for every event as it happens."""
        self._listeners.append(callback)

    def take(self) -> list[VehicleEvent]:
        """The events since the last take."""
        out = list(self._events)
        self._events.clear()
        return out

    def emit(self, veh: GroundVehicle, kind: EventKind, seq: int | None = None, role: ItemRole | None = None,
             text: str = "") -> None:
        """An event of `veh` now, at its clocks and position, about the mission in force on it."""
        ev = VehicleEvent(
            vehicle=veh.name, kind=kind, time_s=veh.mission_time_s(), vehicle_time_s=veh.vehicle_time_s(),
            wall_time_s=time.time(), seq=seq,
            target=role.target if role else None, task=role.task if role else None,
            planned_time_s=role.planned_time_s if role else None,
            lat_deg=None if math.isnan(veh.lat_deg) else veh.lat_deg,
            lon_deg=None if math.isnan(veh.lon_deg) else veh.lon_deg,
            alt_m=None if math.isnan(veh.alt_m) else veh.alt_m, text=text, mission=veh.mission,
        )
        self._events.append(ev)
        for cb in self._listeners:
            cb(ev)


class Progress:
    """Task-event inference: which items a started vehicle has passed, its clock start, tasks done and its end."""

    def __init__(self, stream: EventStream):
        self._emit = stream.emit

    @staticmethod
    def role(veh: GroundVehicle, seq: int) -> ItemRole | None:
        if veh.mission is None or not 0 <= seq < len(veh.mission.roles):
            return None
        return veh.mission.roles[seq]

    def pass_through(self, veh: GroundVehicle, last_seq: int, how: str) -> None:
        """Mark every item up to `last_seq` passed, in order (items the autopilot skipped over count as passed)."""
        if veh.mission is None or not veh.started:
            return
        for seq in range(0, min(last_seq, len(veh.mission.items) - 1) + 1):
            if seq in veh.passed:
                continue
            veh.passed.add(seq)
            role = self.role(veh, seq)
            self._emit(veh, EventKind.ITEM_PASSED, seq, role, text=how)
            if role is None:
                continue
            if role.kind is RoleKind.TAKEOFF and veh.clock_zero_ms is None:
                veh.clock_zero_ms = veh.time_boot_ms
                self._emit(veh, EventKind.CLOCK_START, seq, role, text="airborne after takeoff")
            elif role.kind is RoleKind.TASK:
                self._emit(veh, EventKind.TASK_DONE, seq, role)
            elif role.kind is RoleKind.TERMINATE:
                self.finish(veh, "expended")

    def on_reached(self, veh: GroundVehicle, seq: int) -> None:
        """MISSION_ITEM_REACHED `seq`."""
        self.pass_through(veh, seq, "reached")

    def on_current(self, veh: GroundVehicle, seq: int) -> None:
        """MISSION_CURRENT `seq`: the items before a current item that moved on are passed."""
        if seq == veh.current_seq:
            return
        previous = veh.current_seq
        veh.current_seq = seq
        if not veh.started:
            return
        self._emit(veh, EventKind.ITEM_CURRENT, seq, self.role(veh, seq))
        if previous >= 0 and seq > previous:
            self.pass_through(veh, seq - 1, "current moved on")
        self.check_arrival(veh)

    def check_arrival(self, veh: GroundVehicle) -> None:
        """An endless loiter never reports reached: call it arrived when the vehicle is on its circle (the attacker's
        loiter after its attack waypoint, where an autopilot without flight termination ends, is passed then)."""
        m = veh.mission
        if m is None or not veh.started or veh.current_seq < 0 or veh.current_seq >= len(m.items):
            return
        seq = veh.current_seq
        item = m.items[seq]
        if item.command != MavCmd.NAV_LOITER_UNLIM or seq in veh.arrived or math.isnan(veh.lat_deg):
            return
        radius_m = abs(item.param3) if item.param3 else veh.loiter_radius_m
        dist_m = inverse_deg(veh.lat_deg, veh.lon_deg, item.lat_deg, item.lon_deg).distance_m
        if dist_m > radius_m * 1.25 + 25.0:
            return
        role = self.role(veh, seq)
        relative = item.frame in (MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT)
        alt_now_m = veh.relative_alt_m if relative else veh.alt_m
        # an endless loiter counts as reached at its height by the one acceptance rule (calm air's tolerance)
        if not Acceptance(float(item.z), radius_m, alt_tolerance_m("none")).inside_height(alt_now_m):
            return
        veh.arrived.add(seq)
        self._emit(veh, EventKind.ARRIVED, seq, role, text=f"{dist_m:.0f} m from the loiter centre")
        self.pass_through(veh, seq, "on the loiter")
        if role is not None and role.kind is RoleKind.SINK:
            self.finish(veh, "sink")

    def on_terminated(self, veh: GroundVehicle) -> None:
        """HEARTBEAT in flight termination: the mission's terminate item is passed, the vehicle expended."""
        if veh.mission is not None and veh.started:
            term = [i for i, r in enumerate(veh.mission.roles) if r.kind is RoleKind.TERMINATE]
            if term:
                self.pass_through(veh, term[0], "flight terminated")
        self.finish(veh, "expended")

    def finish(self, veh: GroundVehicle, end: str) -> None:
        if veh.end is not None:
            return
        veh.end = end
        self._emit(veh, EventKind.EXPENDED if end == "expended" else EventKind.IN_SINK)
