"""Commands to vehicles: parameters, COMMAND_LONG/INT with resends, arming, modes per flavour, starting missions, holds."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence

from mission import link as mavlink
from mission.ground.connections import Connections
from mission.ground.errors import CommandError, DispatchError
from mission.ground.events import EventKind, EventStream, Progress
from mission.ground.modes import auto_mode_params, mode_name, mode_request

log = logging.getLogger(__name__)


def command_result_name(code: int) -> str:
    """MAV_RESULT name of a COMMAND_ACK result."""
    return mavlink.enum_name("MAV_RESULT", code)


class Commands:
    """Parameters, commands, modes and mission starts of the connected vehicles, each waited on while every link is read."""

    def __init__(self, connections: Connections, stream: EventStream, progress: Progress):
        self._conn = connections
        self._emit = stream.emit
        self._progress = progress

    def read_param(self, name: str, param_id: str, timeout_s: float = 3.0) -> float | None:
        """The value of parameter `param_id` (PARAM_REQUEST_READ, resent once a second), or None if unanswered."""
        veh = self._conn.vehicle(name)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._conn.send(veh, "PARAM_REQUEST_READ", target_system=veh.system_id, target_component=veh.component_id,
                            param_id=param_id.encode(), param_index=-1)
            param = self._conn.wait(veh, (mavlink.ParamView,), min(1.0, max(0.0, deadline - time.monotonic())),
                                    lambda p: p.name == param_id)
            if param is not None:
                return param.value
        log.info("%s: no PARAM_VALUE for %s", name, param_id)
        return None

    def command(self, name: str, command: int, *params: float, accept_in_progress: bool = True) -> int:
        """Send COMMAND_LONG (resent while unanswered) and return its COMMAND_ACK result; CommandError when refused."""
        veh = self._conn.vehicle(name)
        timeouts = self._conn.timeouts
        p = list(params) + [0.0] * (7 - len(params))
        cmd_name = mavlink.enum_name("MAV_CMD", command)
        texts_before = veh.text_count
        for attempt in range(timeouts.retries + 1):
            self._conn.send(veh, "COMMAND_LONG", target_system=veh.system_id, target_component=veh.component_id,
                            command=command, confirmation=min(attempt, 255), param1=p[0], param2=p[1], param3=p[2],
                            param4=p[3], param5=p[4], param6=p[5], param7=p[6])
            ack = self._conn.wait(veh, (mavlink.CommandAckView,), timeouts.command_s, lambda a: a.command == command)
            if ack is None:
                continue
            ok = ack.result == mavlink.MAV_RESULT_ACCEPTED or (accept_in_progress and ack.result == mavlink.MAV_RESULT_IN_PROGRESS)
            if not ok:
                raise CommandError(f"vehicle {name}: {cmd_name} refused: COMMAND_ACK {command_result_name(ack.result)} ({ack.result})"
                                   + veh.said_since(texts_before))
            return ack.result
        raise CommandError(f"vehicle {name}: {cmd_name}: no COMMAND_ACK after {timeouts.retries} resends")

    def arm(self, name: str, timeout_s: float | None = None) -> None:
        """Arm, retrying while the autopilot refuses (GPS and EKF not ready yet) up to `timeout_s`."""
        veh = self._conn.vehicle(name)
        if veh.armed:
            return
        deadline = time.monotonic() + (self._conn.timeouts.arm_s if timeout_s is None else timeout_s)
        while True:
            try:
                self.command(name, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            except CommandError as exc:
                if time.monotonic() > deadline:
                    raise CommandError(f"vehicle {name}: could not arm within the time limit: {exc}") from exc
                self._conn.pump_for(1.0)
                continue
            end = time.monotonic() + 3.0
            while not veh.armed and time.monotonic() < end:
                self._conn.pump(0.05)
            if veh.armed:
                return
            if time.monotonic() > deadline:
                raise CommandError(f"vehicle {name}: arming accepted but HEARTBEAT never showed armed")

    def set_mode(self, name: str, mode: str | int) -> None:
        """Switch flight mode: a name (AUTO, LOITER, RTL, GUIDED, MANUAL...) or the autopilot's number.

        ArduPilot: DO_SET_MODE with ArduPlane's mode numbers. PX4: its main/sub custom modes.
        Waits until the HEARTBEAT shows the mode.
        """
        veh = self._conn.vehicle(name)
        request = mode_request(veh.flavor, name, mode)
        self.command(name, mavlink.MAV_CMD_DO_SET_MODE, *request.params)
        end = time.monotonic() + 5.0
        while not request.shown(veh.mode) and time.monotonic() < end:
            self._conn.pump(0.05)
        if not request.shown(veh.mode):
            raise CommandError(f"vehicle {name}: mode {mode} accepted but HEARTBEAT still shows {mode_name(veh.flavor, veh.mode)}")

    def start(self, name: str, arm: bool = True) -> None:
        """Start the uploaded mission: arm (if needed), AUTO, MISSION_START.

        For a vehicle airborne at its source the mission clock starts now; for one on the ground it
        starts when its takeoff item is done.
        """
        veh = self._conn.vehicle(name)
        if veh.mission is None:
            raise DispatchError(f"vehicle {name}: start: no mission uploaded")
        if arm:
            self.arm(name)
        has_takeoff = veh.has_takeoff()
        if not has_takeoff and veh.clock_zero_ms is None:
            # airborne at the source: the mission clock starts with the mission (a replan keeps it)
            veh.zero_clock()
        veh.started = True
        if not veh.mission_started and veh.current_seq != 1 and len(veh.mission.items) > 1:
            # a new mission keeps the autopilot's current index: a replan's shorter mission may have its
            # flight termination there, which AUTO would fly at once (before MISSION_START restarts it)
            self.set_current(name, 1)
        self.set_mode(name, "AUTO")
        if not veh.mission_started:
            self.command(name, mavlink.MAV_CMD_MISSION_START, 0.0, 0.0)
            veh.mission_started = True
        if not has_takeoff:
            self._emit(veh, EventKind.STARTED)
            self._emit(veh, EventKind.CLOCK_START, text="airborne at the source")
        else:
            self._emit(veh, EventKind.STARTED, text="taking off")
        if veh.current_seq >= 0:
            cur, veh.current_seq = veh.current_seq, -1
            self._progress.on_current(veh, cur)

    def start_all(self, names: Sequence[str] | None = None, arm: bool = True) -> None:
        """Start several vehicles' missions together (default: every connected one).

        Arms each first (a vehicle on the ground waits for its GPS), then sends AUTO and MISSION_START
        to all in one burst, so that airborne vehicles' mission clocks start within milliseconds of
        wall time of each other, then collects (and where needed resends) the acknowledgements.
        """
        chosen = list(self._conn.vehicles) if names is None else list(names)
        vehs = [self._conn.vehicle(n) for n in chosen]
        send = self._conn.send
        for veh in vehs:
            if veh.mission is None:
                raise DispatchError(f"vehicle {veh.name}: start: no mission uploaded")
        if arm:
            for veh in vehs:
                self.arm(veh.name)
        for veh in vehs:
            p = auto_mode_params(veh.flavor)
            if not veh.mission_started and veh.mission is not None and len(veh.mission.items) > 1:
                send(veh, "MISSION_SET_CURRENT", target_system=veh.system_id, target_component=veh.component_id, seq=1)
            for command, params in ((mavlink.MAV_CMD_DO_SET_MODE, p), (mavlink.MAV_CMD_MISSION_START, (0.0, 0.0, 0.0))):
                send(veh, "COMMAND_LONG", target_system=veh.system_id, target_component=veh.component_id,
                     command=command, param1=params[0], param2=params[1], param3=params[2])
            if not veh.has_takeoff() and veh.clock_zero_ms is None:
                veh.zero_clock()
            # followed from the burst on: a mission whose first item is already within reach (a replan's straight-on
            # can end over the next target) reports it while the acknowledgements are awaited, and must count
            veh.started = True
        for veh in vehs:
            ack = self._conn.wait(veh, (mavlink.CommandAckView,), 2.0 * self._conn.timeouts.command_s,
                                  lambda a: a.command == mavlink.MAV_CMD_MISSION_START)
            veh.mission_started = ack is not None and ack.result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS)
            # what the burst did not get done (a lost packet, a refused mode) is redone with resends
            self.start(veh.name, arm=False)

    def set_current(self, name: str, seq: int) -> None:
        """Make item `seq` the current one (MISSION_SET_CURRENT, resent until MISSION_CURRENT shows it)."""
        veh = self._conn.vehicle(name)
        timeouts = self._conn.timeouts
        for _ in range(timeouts.retries + 1):
            self._conn.send(veh, "MISSION_SET_CURRENT", target_system=veh.system_id, target_component=veh.component_id, seq=seq)
            end = time.monotonic() + timeouts.command_s
            while time.monotonic() < end:
                self._conn.pump(0.05)
                if veh.current_seq == seq:
                    return
        raise CommandError(f"vehicle {name}: MISSION_SET_CURRENT {seq}: MISSION_CURRENT still {veh.current_seq}")

    def reposition(self, name: str, lat_deg: float, lon_deg: float, alt_m: float, counter_clockwise: bool = False) -> None:
        """GUIDED go-to (COMMAND_INT DO_REPOSITION, AMSL altitude); the vehicle then loiters there, on its default
        radius, clockwise or `counter_clockwise` (param4 1; 0 is clockwise: ArduPlane reads NaN as clockwise since
        4.x and as counter-clockwise before)."""
        veh = self._conn.vehicle(name)
        timeouts = self._conn.timeouts
        command = mavlink.MAV_CMD_DO_REPOSITION
        for _ in range(timeouts.retries + 1):
            self._conn.send(veh, "COMMAND_INT", target_system=veh.system_id, target_component=veh.component_id,
                            frame=mavlink.MAV_FRAME_GLOBAL_INT, command=command, param1=-1.0,
                            param2=float(mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE), param4=1.0 if counter_clockwise else 0.0,
                            x=int(round(lat_deg * 1e7)), y=int(round(lon_deg * 1e7)), z=float(alt_m))
            ack = self._conn.wait(veh, (mavlink.CommandAckView,), timeouts.command_s, lambda a: a.command == command)
            if ack is None:
                continue
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise CommandError(f"vehicle {name}: MAV_CMD_DO_REPOSITION refused: COMMAND_ACK {command_result_name(ack.result)} ({ack.result})")
            return
        raise CommandError(f"vehicle {name}: MAV_CMD_DO_REPOSITION: no COMMAND_ACK after {timeouts.retries} resends")

    def change_speed(self, name: str, airspeed_m_s: float) -> None:
        """Command a new airspeed (DO_CHANGE_SPEED, speed type airspeed, throttle unchanged)."""
        self.command(name, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0.0, float(airspeed_m_s), -1.0)
