"""Telemetry: what each MAVLink message read from a vehicle changes in its state, and asking for and waiting on it."""

from __future__ import annotations

import logging
import math
import time

from mission import link as mavlink
from mission.ground.connections import Connections
from mission.ground.errors import DispatchError
from mission.ground.events import EventKind, EventStream, Progress
from mission.ground.modes import mode_name
from mission.ground.state import GroundVehicle

log = logging.getLogger(__name__)

SLOW_TELEMETRY_FACTOR = 4  # MISSION_CURRENT and SYSTEM_TIME come this many times less often than positions

_PROTOCOL_TYPES = frozenset(
    {"PARAM_VALUE", "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "COMMAND_ACK"}
)


class TelemetryDecoder:
    """Reads one message of a vehicle into its state: ids and mode from HEARTBEAT, clocks, position, mission progress
    (through `Progress`), texts; protocol answers go to the vehicle's inbox for whoever waits on them."""

    def __init__(self, stream: EventStream, progress: Progress, source_system: int):
        self._emit = stream.emit
        self._progress = progress
        self._source_system = source_system

    def __call__(self, veh: GroundVehicle, msg: mavlink.Message) -> None:
        mtype = msg.get_type()
        if mtype == "HEARTBEAT":
            self._heartbeat(veh, mavlink.HeartbeatView.of(msg))
            return
        if veh.system_id == 0 or msg.get_srcSystem() != veh.system_id:
            return
        if mtype in _PROTOCOL_TYPES:
            target = getattr(msg, "target_system", self._source_system)
            if target in (0, self._source_system):
                veh.proto.append(mavlink.VIEWS[mtype](msg))
            return
        if mtype == "GLOBAL_POSITION_INT":
            p = mavlink.PositionView.of(msg)
            self._clock(veh, p.time_boot_ms)
            veh.lat_deg, veh.lon_deg, veh.alt_m, veh.relative_alt_m = p.lat_deg, p.lon_deg, p.alt_m, p.relative_alt_m
            if p.heading_deg is not None:
                veh.heading_deg = p.heading_deg
            veh.groundspeed_m_s = math.hypot(p.north_m_s, p.east_m_s)
            veh.ground_velocity_m_s = (p.east_m_s, p.north_m_s)
            veh.climb_m_s = -p.down_m_s
            self._progress.check_arrival(veh)
        elif mtype == "ATTITUDE":
            a = mavlink.AttitudeView.of(msg)
            self._clock(veh, a.time_boot_ms)
            veh.roll_deg = math.degrees(a.roll_rad)
        elif mtype == "SYSTEM_TIME":
            self._clock(veh, mavlink.ClockView.of(msg).time_boot_ms)
        elif mtype == "VFR_HUD":
            air = mavlink.AirDataView.of(msg)
            veh.airspeed_m_s, veh.groundspeed_m_s = air.airspeed_m_s, air.groundspeed_m_s
        elif mtype == "HOME_POSITION":
            veh.home_alt_m = mavlink.HomeView.of(msg).alt_m
        elif mtype in ("MISSION_CURRENT", "MISSION_ITEM_REACHED"):
            item = mavlink.MissionSeqView.of(msg)
            if item.reached:
                self._progress.on_reached(veh, item.seq)
            else:
                self._progress.on_current(veh, item.seq)
        elif mtype == "STATUSTEXT":
            text = mavlink.TextView.of(msg).text
            veh.texts.append(text)
            veh.text_count += 1
            log.info("%s: %s", veh.name, text)
            self._emit(veh, EventKind.TEXT, text=text)

    @staticmethod
    def _clock(veh: GroundVehicle, time_boot_ms: int) -> None:
        veh.time_boot_ms = time_boot_ms
        if veh.clock_zero_pending and veh.clock_zero_ms is None:
            veh.clock_zero_ms, veh.clock_zero_pending = veh.time_boot_ms, False

    def _heartbeat(self, veh: GroundVehicle, hb: mavlink.HeartbeatView) -> None:
        if hb.vehicle_type == mavlink.MAV_TYPE_GCS or hb.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return
        if veh.system_id == 0:
            veh.system_id = hb.src_system
            veh.component_id = hb.src_component
            veh.autopilot = hb.autopilot
        if hb.src_system != veh.system_id:
            return
        veh.last_heartbeat_wall_s = time.monotonic()
        if veh.link_lost:
            veh.link_lost = False
            self._emit(veh, EventKind.LINK_REGAINED)
        if hb.armed != veh.armed:
            veh.armed = hb.armed
            self._emit(veh, EventKind.ARMED if hb.armed else EventKind.DISARMED)
        if hb.custom_mode != veh.mode:
            veh.mode = hb.custom_mode
            self._emit(veh, EventKind.MODE, text=mode_name(veh.flavor, veh.mode))
        veh.system_status = hb.system_status
        if hb.system_status == mavlink.MAV_STATE_FLIGHT_TERMINATION and not veh.terminated:
            veh.terminated = True
            self._progress.on_terminated(veh)


class Telemetry:
    """Asking a vehicle for its telemetry, and waiting for what a step needs of it (position, home, on the ground)."""

    def __init__(self, connections: Connections, telemetry_hz: float):
        self._conn = connections
        self.telemetry_hz = telemetry_hz

    def request(self, veh: GroundVehicle) -> None:
        """Ask for position and airspeed at `telemetry_hz`, the current item and the clock a quarter as often."""
        send = self._conn.send
        # ArduPilot honours the old stream requests; SET_MESSAGE_INTERVAL covers the rest
        rate = max(1, int(round(self.telemetry_hz)))
        send(veh, "REQUEST_DATA_STREAM", target_system=veh.system_id, target_component=veh.component_id,
             req_stream_id=mavlink.MAV_DATA_STREAM_ALL, req_message_rate=rate, start_stop=1)
        interval_us = int(1e6 / max(0.1, self.telemetry_hz))
        # position and airspeed at the full rate; the current item (also sent when it changes) and the clock (also
        # in every position) a quarter as often: fewer messages for a busy ground side to read
        for msg_id, every in ((mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1), (mavlink.MAVLINK_MSG_ID_VFR_HUD, 1),
                              (mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, SLOW_TELEMETRY_FACTOR),
                              (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, SLOW_TELEMETRY_FACTOR)):
            send(veh, "COMMAND_LONG", target_system=veh.system_id, target_component=veh.component_id,
                 command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, param1=msg_id, param2=interval_us * every)

    def _wait_heard(self, veh: GroundVehicle, value: str, wait_s: float) -> None:
        """Read every link until `veh`'s `value` (an attribute, NaN until heard) is heard, or `wait_s` passed."""
        deadline = time.monotonic() + wait_s
        while math.isnan(getattr(veh, value)) and time.monotonic() < deadline:
            self._conn.pump(0.05)

    def on_ground(self, name: str, wait_s: float = 5.0) -> bool:
        """True when vehicle `name` sits on the ground (disarmed and not moving), judged from telemetry."""
        veh = self._conn.vehicle(name)
        self._wait_heard(veh, "groundspeed_m_s", wait_s)
        if math.isnan(veh.groundspeed_m_s):
            raise DispatchError(f"vehicle {name}: no position telemetry within {wait_s:.0f} s")
        return not veh.armed and veh.groundspeed_m_s < 3.0

    def home_alt_m(self, name: str, wait_s: float = 60.0) -> float:
        """The AMSL altitude of the vehicle's home (HOME_POSITION, requested once a second until set).

        ArduPilot sets home with its first GPS fix; GLOBAL_POSITION_INT reads ~0 m before that, so a
        vehicle on the ground must be asked for its home before home-relative altitudes mean anything.
        """
        veh = self._conn.vehicle(name)
        deadline = time.monotonic() + wait_s
        next_request = 0.0
        while veh.home_alt_m is None:
            now = time.monotonic()
            if now > deadline:
                raise DispatchError(f"vehicle {name}: no HOME_POSITION within {wait_s:.0f} s (no GPS fix yet?)")
            if now >= next_request:
                self._conn.send(veh, "COMMAND_LONG", target_system=veh.system_id, target_component=veh.component_id,
                                command=mavlink.MAV_CMD_REQUEST_MESSAGE, param1=float(mavlink.MAVLINK_MSG_ID_HOME_POSITION))
                next_request = now + 1.0
            self._conn.pump(0.05)
        return veh.home_alt_m

    def position_alt_m(self, name: str, wait_s: float = 5.0) -> float:
        """The vehicle's AMSL altitude from GLOBAL_POSITION_INT (waits up to `wait_s` for one)."""
        veh = self._conn.vehicle(name)
        self._wait_heard(veh, "alt_m", wait_s)
        if math.isnan(veh.alt_m):
            raise DispatchError(f"vehicle {name}: no GLOBAL_POSITION_INT within {wait_s:.0f} s")
        return veh.alt_m
