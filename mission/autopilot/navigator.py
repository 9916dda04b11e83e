"""How the simulated autopilot flies a mission: modes, the current item, NAV and DO items, reached, RTL, loiters."""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING

from dynamics.geodesy import GeoPoint, flat_distance_m
from dynamics.guidance import Turn
from mission import link
from mission.autopilot.params import WP_LOITER_RAD_DEFAULT_M
from mission.autopilot.protocol import DO_COMMANDS, RELATIVE_FRAMES
from mission.items import MissionItem

if TYPE_CHECKING:
    from mission.autopilot.loop import SimVehicle

MIN_RADIUS_M = 2.0  # a waypoint is reached within this however small its radius (guidance needs a leg >= 1 m)


class NavKind(enum.Enum):
    """What the navigator flies for the current item."""

    NONE = enum.auto()  # not started
    WAYPOINT = enum.auto()
    TAKEOFF = enum.auto()  # airborne already: reached at once
    RTL = enum.auto()
    LOITER_UNLIM = enum.auto()
    LOITER_TIME = enum.auto()
    LOITER_TURNS = enum.auto()


class Phase(enum.Enum):
    """Where a waypoint approach is."""

    NONE = enum.auto()
    TURN = enum.auto()  # heading hold toward the point, the way the model's path turns
    LEG = enum.auto()  # straight-line following to it


_LOITERS = {link.MavCmd.NAV_LOITER_UNLIM: NavKind.LOITER_UNLIM, link.MavCmd.NAV_LOITER_TIME: NavKind.LOITER_TIME,
            link.MavCmd.NAV_LOITER_TURNS: NavKind.LOITER_TURNS}


class Nav:
    """What the navigator is doing for the current mission item (mutable, one per item)."""

    __slots__ = ("seq", "started", "kind", "target", "radius_m", "loiter_start_s", "phase", "phase_start_s",
                 "turn_sign", "turn_left_deg", "last_heading_deg", "turn_airspeed_m_s")

    def __init__(self) -> None:
        self.seq = -1
        self.started = False
        self.kind = NavKind.NONE
        self.target: tuple[float, float, float] | None = None  # lat, lon, alt AMSL
        self.radius_m = 0.0
        self.loiter_start_s: float | None = None
        self.phase = Phase.NONE  # waypoints: TURN (heading hold toward it), then LEG (straight-line following)
        self.phase_start_s = 0.0
        self.turn_sign: int | None = None  # the approach turn's direction (+1 right), None: not decided yet
        self.turn_left_deg = 0.0  # how much more of it (nose, as the model's air-frame angle) before it is decided again
        self.last_heading_deg = 0.0
        self.turn_airspeed_m_s = 0.0  # the airspeed the turn was decided at (its radius goes as its square)



class Navigator:
    """SimVehicle's navigation: entering a mode, stepping through the mission's items (a mixin of SimVehicle)."""

    def _home_item(self: SimVehicle) -> MissionItem:
        lat, lon, alt = self.home
        return MissionItem(seq=0, frame=link.MAV_FRAME_GLOBAL, command=link.MavCmd.NAV_WAYPOINT, current=0,
                           autocontinue=1, x=round(lat * 1e7), y=round(lon * 1e7), z=alt)

    def _mission_changed(self: SimVehicle) -> None:
        # a new mission, a clear or a new current item: navigation starts that item afresh
        self._jumps.clear()
        self._mission_complete = False
        self._restart_nav()
        self._send_named("MISSION_CURRENT")

    def _restart_nav(self: SimVehicle) -> None:
        self._nav = Nav()
        if self.mode == link.PlaneMode.AUTO and not self.expended:
            self._navigate()

    def _enter_mode(self: SimVehicle, mode: link.PlaneMode) -> None:
        changed = mode != self.mode
        self.mode = mode
        self._nav = Nav()
        s = self._status
        radius = self.params["WP_LOITER_RAD"]
        if self.expended:
            return
        if mode == link.PlaneMode.AUTO:
            self._navigate()
        elif mode in (link.PlaneMode.LOITER, link.PlaneMode.CIRCLE):
            self._loiter((s.lat_deg, s.lon_deg, s.alt_m), radius)
        elif mode == link.PlaneMode.RTL:
            self._rtl()
        elif mode == link.PlaneMode.GUIDED:
            if self._guided_target is None:
                self._loiter((s.lat_deg, s.lon_deg, s.alt_m), radius)
            else:
                lat, lon, alt, r = self._guided_target
                self._loiter((lat, lon, alt), r)
        else:  # MANUAL, STABILIZE, FBWA, FBWB, CRUISE: wings level on the current heading and altitude
            self.pilot.fly_heading(s.heading_deg, alt_m=s.alt_m, airspeed_m_s=self.target_airspeed_m_s)
        if changed:
            self._send_named("HEARTBEAT")

    def _rtl(self: SimVehicle) -> None:
        s = self._status
        rtl_cm = self.params["ALT_HOLD_RTL"]
        alt = s.alt_m if rtl_cm < 0 else self.home[2] + rtl_cm / 100.0
        self._loiter((self.home[0], self.home[1], alt), self.params["WP_LOITER_RAD"])

    def _loiter(self: SimVehicle, center: tuple[float, float, float], radius_m: float) -> None:
        turn = Turn.RIGHT if radius_m >= 0 else Turn.LEFT
        r = abs(radius_m) if radius_m != 0 else abs(self.params["WP_LOITER_RAD"]) or WP_LOITER_RAD_DEFAULT_M
        self.pilot.loiter(GeoPoint(center[0], center[1], center[2]), radius_m=r, turn=turn, alt_m=center[2],
                          airspeed_m_s=self.target_airspeed_m_s)
        self._nav.target = center
        self._nav.radius_m = r

    def _terminate(self: SimVehicle, why: str) -> None:
        if self.expended:
            return
        self.expended = True
        self.armed = False
        self.mission.denied = True
        self.mission.upload = None
        self._statustext(link.MAV_SEVERITY_CRITICAL, why)
        self._send_named("HEARTBEAT")

    def _item_alt_m(self: SimVehicle, item: MissionItem) -> float:
        if item.frame in RELATIVE_FRAMES:
            return self.home[2] + item.z
        return item.z

    def _item_position(self: SimVehicle, item: MissionItem) -> tuple[float, float, float]:
        s = self._status
        if item.x == 0 and item.y == 0:
            # ArduPilot: a location of 0,0 means "here"
            return (s.lat_deg, s.lon_deg, self._item_alt_m(item) if item.z != 0 else s.alt_m)
        return (item.x / 1e7, item.y / 1e7, self._item_alt_m(item))

    def _reach(self: SimVehicle, seq: int, text: str) -> None:
        self.reached.append(seq)
        # position first: a ground station sees where the aircraft was when the item was reached
        self._send_named("GLOBAL_POSITION_INT")
        self._send(link.message("MISSION_ITEM_REACHED", seq=seq))
        self._statustext(link.MAV_SEVERITY_INFO, text)

    def _advance_item(self: SimVehicle) -> None:
        nxt = self.mission.current_seq + 1
        if nxt >= self.mission.count:
            self._mission_complete = True
            self._statustext(link.MAV_SEVERITY_INFO, "Mission complete, changing mode to RTL")
            self._enter_mode(link.PlaneMode.RTL)
            return
        self.mission.current_seq = nxt
        self._nav = Nav()
        self._send_named("MISSION_CURRENT")

    def _navigate(self: SimVehicle) -> None:
        if self.expended or self.mode != link.PlaneMode.AUTO:
            return
        for _ in range(64):  # DO items run at once; a DO_JUMP loop without a NAV item must not hang us
            seq = self.mission.current_seq
            if seq <= 0 or seq >= self.mission.count:
                if self.mission.count <= 1:
                    self._advance_item()  # nothing to fly: "mission complete" -> RTL
                    return
                self.mission.current_seq = 1
                seq = 1
            item = self.mission.items[seq]
            nav = self._nav
            if nav.seq != seq:
                nav = self._nav = Nav()
                nav.seq = seq
            cmd = item.command
            if cmd in DO_COMMANDS:
                if not self._do_command(seq, item):
                    return
                continue
            if not nav.started:
                self._start_nav(nav, item)
            if not self._nav_done(nav, item):
                return
            self._advance_item()
            if self.mode != link.PlaneMode.AUTO:
                return

    def _do_command(self: SimVehicle, seq: int, item: MissionItem) -> bool:
        """Run a DO item; True to go on with the next item in this period."""
        cmd = item.command
        if cmd == link.MavCmd.DO_CHANGE_SPEED:
            self._change_speed(item.param2)
            self._reach(seq, f"Speed set to {self.target_airspeed_m_s:.1f} m/s")
            self._advance_item()
            return self.mode == link.PlaneMode.AUTO
        if cmd == link.MavCmd.DO_JUMP:
            target = int(item.param1)
            repeat = int(item.param2) if math.isfinite(item.param2) else 0
            left = self._jumps.get(seq, repeat)
            if (left > 0 or repeat < 0) and 1 <= target < self.mission.count:
                if repeat >= 0:
                    self._jumps[seq] = left - 1
                self.mission.current_seq = target
                self._nav = Nav()
                self._send_named("MISSION_CURRENT")
                return True
            self._advance_item()
            return self.mode == link.PlaneMode.AUTO
        if cmd == link.MavCmd.DO_FLIGHTTERMINATION:
            if item.param1 >= 0.5:
                self._reach(seq, f"Mission item {seq}: flight terminated")
                self._terminate("Flight terminated: vehicle expended")
                return False
            self._advance_item()
            return self.mode == link.PlaneMode.AUTO
        self._advance_item()
        return self.mode == link.PlaneMode.AUTO

    def _start_nav(self: SimVehicle, nav: Nav, item: MissionItem) -> None:
        nav.started = True
        cmd = item.command
        if cmd == link.MavCmd.NAV_RETURN_TO_LAUNCH:
            nav.kind = NavKind.RTL
            self._rtl()
            return
        target = self._item_position(item)
        nav.target = target
        if cmd == link.MavCmd.NAV_WAYPOINT or cmd == link.MavCmd.NAV_TAKEOFF:
            nav.kind = NavKind.WAYPOINT if cmd == link.MavCmd.NAV_WAYPOINT else NavKind.TAKEOFF
            radius = item.param2 if math.isfinite(item.param2) and item.param2 > 0 else self.params["WP_RADIUS"]
            nav.radius_m = radius
            nav.phase = Phase.TURN
            nav.phase_start_s = self.sim_time_s
            nav.turn_sign = None
            self.pilot.hold(alt_m=target[2], airspeed_m_s=self.target_airspeed_m_s)
            return
        # loiters: param3 is the radius (negative: counter-clockwise), 0 -> WP_LOITER_RAD
        nav.kind = _LOITERS[cmd]
        radius = item.param3 if math.isfinite(item.param3) and item.param3 != 0 else self.params["WP_LOITER_RAD"]
        self._loiter(target, radius)

    def _nav_done(self: SimVehicle, nav: Nav, item: MissionItem) -> bool:
        s = self._status
        seq = nav.seq
        if nav.kind in (NavKind.WAYPOINT, NavKind.TAKEOFF):
            assert nav.target is not None
            if nav.kind == NavKind.TAKEOFF:
                self._reach(seq, f"Takeoff complete at {s.alt_m:.0f} m")
                return True
            dist = flat_distance_m(s.lat_deg, s.lon_deg, nav.target[0], nav.target[1])
            if dist <= max(nav.radius_m, MIN_RADIUS_M):
                self._reach(seq, f"Reached waypoint #{seq} dist {dist:.0f}m")
                return True
            if nav.phase == Phase.LEG:
                if s.leg_done:
                    # ArduPlane: crossing the line through the waypoint, square to the leg, also completes it
                    self._reach(seq, f"Passed waypoint #{seq} dist {dist:.0f}m")
                    return True
                return False
            self._turn_toward(nav)
            return False
        if nav.kind == NavKind.LOITER_TIME:
            if nav.loiter_start_s is None:
                if s.loiter_captured:
                    nav.loiter_start_s = self.sim_time_s
                return False
            if self.sim_time_s - nav.loiter_start_s < max(0.0, item.param1):
                return False
            if item.param4 >= 1.0 and not self._heading_to_next_ok():
                return False
            self._reach(seq, f"Loiter time {item.param1:.0f}s done")
            return True
        if nav.kind == NavKind.LOITER_TURNS:
            if not s.loiter_captured or s.loiter_angle_deg < 360.0 * max(0.0, item.param1):
                return False
            if item.param4 >= 1.0 and not self._heading_to_next_ok():
                return False
            self._reach(seq, f"Loiter {item.param1:g} turns done")
            return True
        return False  # LOITER_UNLIM, RTL: never done

