"""What the ground side knows of each vehicle: its link and ids, latest telemetry, mission tracking, and the typed state."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from mission import link as mavlink
from mission.ground.modes import mode_name
from mission.items import Flavor, RoleKind, VehicleMission

#: loiter radius assumed until the autopilot's WP_LOITER_RAD is read (ArduPlane's default)
DEFAULT_LOITER_RADIUS_M = 60.0


@dataclass(frozen=True)
class DispatchTimeouts:
    """Wall-clock limits of the protocol steps (seconds)."""

    heartbeat_s: float = 30.0
    item_s: float = 0.5  # no request / item within this: resend
    retries: int = 12  # resends of one step before giving up
    boot_s: float = 60.0  # how long "no space" answers (ArduPilot still booting) are retried
    command_s: float = 1.0
    arm_s: float = 90.0  # arming is refused until GPS and EKF are ready
    link_lost_s: float = 5.0  # wall seconds without HEARTBEAT before a vehicle's link counts as lost


@dataclass(frozen=True)
class VehicleState:
    """The latest telemetry of one vehicle (NaN where not yet heard)."""

    name: str
    system_id: int
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    relative_alt_m: float
    heading_deg: float
    groundspeed_m_s: float
    airspeed_m_s: float
    mode: int
    mode_name: str
    armed: bool
    system_status: int
    current_seq: int
    vehicle_time_s: float
    time_s: float | None  # mission clock
    terminated: bool
    finished: bool
    end: str | None  # "expended" | "sink" once there
    link_lost: bool = False
    ground_velocity_m_s: tuple[float, float] = (math.nan, math.nan)  # east, north (GLOBAL_POSITION_INT vy, vx)
    climb_m_s: float = math.nan  # up (GLOBAL_POSITION_INT -vz)
    roll_deg: float = math.nan  # positive right wing down (ATTITUDE)


class GroundVehicle:
    """Book-keeping of one connected vehicle: link, ids, telemetry, protocol inbox, mission tracking."""

    def __init__(self, name: str, link: mavlink.Link, flavor: Flavor):
        self.name = name
        self.link = link
        self.flavor = flavor
        self.system_id = 0
        self.component_id = 0
        self.autopilot = 0
        self.proto: deque[mavlink.View] = deque(maxlen=2000)
        self.lat_deg = math.nan
        self.lon_deg = math.nan
        self.alt_m = math.nan
        self.relative_alt_m = math.nan
        self.heading_deg = math.nan
        self.roll_deg = math.nan
        self.groundspeed_m_s = math.nan
        self.ground_velocity_m_s = (math.nan, math.nan)  # east, north
        self.climb_m_s = math.nan
        self.airspeed_m_s = math.nan
        self.mode = -1
        self.armed = False
        self.system_status = 0
        self.current_seq = -1
        self.time_boot_ms: int | None = None
        self.home_alt_m: float | None = None
        self.loiter_radius_m = DEFAULT_LOITER_RADIUS_M  # WP_LOITER_RAD once read
        self.texts: deque[str] = deque(maxlen=50)
        self.text_count = 0  # STATUSTEXTs received so far
        self.rtt_s: float | None = None  # smoothed request -> answer time of the mission protocol
        self.last_heartbeat_wall_s = 0.0
        self.link_lost = False
        # mission tracking
        self.mission: VehicleMission | None = None
        self.started = False
        self.mission_started = False  # MISSION_START acknowledged for the current mission
        self.clock_zero_ms: int | None = None
        self.clock_zero_pending = False  # started before any clock was heard: the first one is mission time 0
        self.passed: set[int] = set()
        self.arrived: set[int] = set()
        self.end: str | None = None
        self.terminated = False

    def vehicle_time_s(self) -> float | None:
        return None if self.time_boot_ms is None else self.time_boot_ms / 1000.0

    def mission_time_s(self) -> float | None:
        if self.time_boot_ms is None or self.clock_zero_ms is None:
            return None
        return (self.time_boot_ms - self.clock_zero_ms) / 1000.0

    def zero_clock(self) -> None:
        """Mission time 0 is now; with no clock heard yet (connect returns on the first HEARTBEAT, which
        carries none, and a fleet's clocks stand still until their epoch) it is the first one heard."""
        if self.time_boot_ms is None:
            self.clock_zero_pending = True
        else:
            self.clock_zero_ms = self.time_boot_ms

    def has_takeoff(self) -> bool:
        return self.mission is not None and any(r.kind is RoleKind.TAKEOFF for r in self.mission.roles)

    def track(self, mission: VehicleMission, keep_clock: bool) -> None:
        """Follow `mission`, just uploaded, from its start: nothing passed, not started; the mission clock again
        from zero unless `keep_clock` (a replanned mission keeps the clock of the first)."""
        self.mission = mission
        self.passed.clear()
        self.arrived.clear()
        self.end = None
        # following starts again with start(), which flies the new mission from its first item
        self.started = False
        self.mission_started = False
        if not keep_clock:
            self.clock_zero_ms, self.clock_zero_pending = None, False

    def said_since(self, texts_before: int) -> str:
        """'; autopilot says: ...' with the STATUSTEXTs received since `texts_before`, or ''."""
        new = min(self.text_count - texts_before, len(self.texts))
        if new <= 0:
            return ""
        return "; autopilot says: " + " | ".join(list(self.texts)[-new:][-3:])

    def state(self) -> VehicleState:
        """The latest telemetry and mission progress."""
        vt = self.vehicle_time_s()
        return VehicleState(
            name=self.name, system_id=self.system_id, lat_deg=self.lat_deg, lon_deg=self.lon_deg, alt_m=self.alt_m,
            relative_alt_m=self.relative_alt_m, heading_deg=self.heading_deg, groundspeed_m_s=self.groundspeed_m_s,
            ground_velocity_m_s=self.ground_velocity_m_s, climb_m_s=self.climb_m_s, roll_deg=self.roll_deg,
            airspeed_m_s=self.airspeed_m_s, mode=self.mode,
            mode_name=mode_name(self.flavor, self.mode) if self.mode >= 0 else "",
            armed=self.armed, system_status=self.system_status, current_seq=self.current_seq,
            vehicle_time_s=math.nan if vt is None else vt, time_s=self.mission_time_s(), terminated=self.terminated,
            finished=self.end is not None, end=self.end, link_lost=self.link_lost,
        )
