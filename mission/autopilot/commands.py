"""How the simulated autopilot answers commands: COMMAND_LONG/INT, SET_MODE, message intervals, as ArduPlane."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from mission import link
from mission.autopilot.params import finite_int
from mission.autopilot.protocol import RELATIVE_FRAMES
from mission.autopilot.telemetry import FIELDS, STREAMABLE, default_intervals, message_name

if TYPE_CHECKING:
    from mission.autopilot.loop import SimVehicle

FORCE_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in flight
# the modes this vehicle flies (the others are refused as unsupported)
FLYABLE_MODES = {
    link.PlaneMode.MANUAL, link.PlaneMode.CIRCLE, link.PlaneMode.STABILIZE, link.PlaneMode.FLY_BY_WIRE_A,
    link.PlaneMode.FLY_BY_WIRE_B, link.PlaneMode.CRUISE, link.PlaneMode.AUTO, link.PlaneMode.RTL,
    link.PlaneMode.LOITER, link.PlaneMode.GUIDED,
}


class Commands:
    """SimVehicle's receiving side: which messages are ours and what each command does (a mixin of SimVehicle)."""

    def _addressed_to_us(self: SimVehicle, msg: Any) -> bool:
        ts = getattr(msg, "target_system", None)
        if ts is None:
            return True
        if ts not in (0, self.config.sysid):
            return False
        tc = getattr(msg, "target_component", 0)
        return tc in (0, link.MAV_COMP_ID_AUTOPILOT1)

    def _handle(self: SimVehicle, msg: Any, peer: int, now_wall_s: float) -> None:
        mtype = msg.get_type()
        if mtype == "HEARTBEAT" or mtype.startswith("UNKNOWN") or not self._addressed_to_us(msg):
            return
        if self.mission.handle(msg, peer, now_wall_s):
            return
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, peer)
        elif mtype == "SET_MODE":
            mode = link.SetModeView.of(msg)
            result = self._set_mode(mode.custom_mode, mode.base_mode)
            self._ack_command((msg.get_srcSystem(), msg.get_srcComponent()), peer, link.MAVLINK_MSG_ID_SET_MODE, result)
        elif mtype == "PARAM_REQUEST_LIST":
            self._on_param_request_list(peer)
        elif mtype == "PARAM_REQUEST_READ":
            self._on_param_request_read(link.ParamReadView.of(msg), peer)
        elif mtype == "PARAM_SET":
            self._on_param_set(link.ParamSetView.of(msg), peer)
        elif mtype == "REQUEST_DATA_STREAM":
            return  # ArduPilot's legacy stream rates: our streams are set by SET_MESSAGE_INTERVAL

    def _ack_command(self: SimVehicle, src: tuple[int, int], peer: int, command: int, result: int) -> None:
        self._send(link.message("COMMAND_ACK", command=command, result=result, target_system=src[0],
                                target_component=src[1]), peer)

    def _on_command(self: SimVehicle, msg: Any, peer: int) -> None:
        command = link.CommandView.of(msg)
        self._after_ack.clear()
        result = self._command(command, peer)
        if result is not None:
            self._ack_command((command.src_system, command.src_component), peer, command.command, result)
        for send in self._after_ack:
            send()
        self._after_ack.clear()

    def _command(self: SimVehicle, command: link.CommandView, peer: int) -> int | None:
        """What the command does; its COMMAND_ACK result, or None for none."""
        cmd, p, lat, lon, alt = command.command, command.params, command.lat_deg, command.lon_deg, command.alt_m
        frame = command.frame
        R = link
        if cmd == R.MavCmd.REQUEST_MESSAGE:
            name = message_name(p[0])
            if name is None or (name not in FIELDS and name != "PARAM_VALUE"):
                return R.MAV_RESULT_UNSUPPORTED if name is None else R.MAV_RESULT_DENIED
            # as ArduPilot: the ACK first, then the message
            self._after_ack.append(lambda: self._send_named(name, peer, param2=p[1]))
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MavCmd.REQUEST_AUTOPILOT_CAPABILITIES:
            self._after_ack.append(lambda: self._send_named("AUTOPILOT_VERSION", peer))
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MavCmd.SET_MESSAGE_INTERVAL:
            return self._set_interval(p[0], p[1])
        if cmd == R.MavCmd.GET_HOME_POSITION:
            self._after_ack.append(lambda: self._send_named("HOME_POSITION", peer))
            return R.MAV_RESULT_ACCEPTED
        if self.expended:
            return R.MAV_RESULT_DENIED
        if cmd == R.MavCmd.COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                self.armed = True
                return R.MAV_RESULT_ACCEPTED
            if finite_int(p[1]) != FORCE_DISARM_MAGIC:
                self._statustext(R.MAV_SEVERITY_CRITICAL, "Disarm refused: flying")
                return R.MAV_RESULT_DENIED
            self.armed = False  # forced: the engine stops; the aircraft glides on its guidance
            self._statustext(R.MAV_SEVERITY_WARNING, "Disarmed in flight (forced)")
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MavCmd.MISSION_START:
            if self.mission.count <= 1:
                self._statustext(R.MAV_SEVERITY_WARNING, "Mission start refused: no mission")
                return R.MAV_RESULT_FAILED
            first = int(p[0]) if math.isfinite(p[0]) and 1 <= p[0] < self.mission.count else 1
            self._jumps.clear()
            self._mission_complete = False
            self.mission.current_seq = first
            self._enter_mode(R.PlaneMode.AUTO)
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MavCmd.DO_SET_MODE:
            return self._set_mode(int(p[1]) if math.isfinite(p[1]) else -1, int(p[0]) if math.isfinite(p[0]) else 0)
        if cmd == R.MavCmd.DO_CHANGE_SPEED:
            return R.MAV_RESULT_ACCEPTED if self._change_speed(p[1]) else R.MAV_RESULT_DENIED
        if cmd == R.MavCmd.DO_REPOSITION:
            if not (finite_int(p[1]) & R.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE) and self.mode != R.PlaneMode.GUIDED:
                return R.MAV_RESULT_DENIED
            if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
                return R.MAV_RESULT_DENIED
            if not math.isfinite(alt):
                alt = self._status.alt_m
            elif frame in RELATIVE_FRAMES:
                alt += self.home[2]
            # ArduPlane's rules: param3 > 0 is the loiter radius, else WP_LOITER_RAD's; param4 (yaw) other than 0 or
            # NaN loiters counter-clockwise, as does a negative WP_LOITER_RAD
            default = self.params["WP_LOITER_RAD"]
            radius = p[2] if math.isfinite(p[2]) and p[2] > 0 else abs(default)
            ccw = (math.isfinite(p[3]) and p[3] != 0) or default < 0
            if math.isfinite(p[0]) and p[0] > 0:
                self._change_speed(p[0])
            self._guided_target = (lat, lon, alt, -radius if ccw else radius)
            self._enter_mode(R.PlaneMode.GUIDED)
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MavCmd.DO_SET_MISSION_CURRENT:
            seq = int(p[0]) if math.isfinite(p[0]) else -1
            if not self.mission.set_current(seq):
                return R.MAV_RESULT_DENIED
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MavCmd.DO_FLIGHTTERMINATION:
            if p[0] >= 0.5:
                self._terminate("Flight terminated by command")
            return R.MAV_RESULT_ACCEPTED
        if cmd == R.MavCmd.NAV_RETURN_TO_LAUNCH:
            return self._set_mode(int(R.PlaneMode.RTL), R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if cmd == R.MavCmd.NAV_LOITER_UNLIM:
            return self._set_mode(int(R.PlaneMode.LOITER), R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        return R.MAV_RESULT_UNSUPPORTED

    def _set_mode(self: SimVehicle, custom_mode: int, base_mode: int) -> int:
        if self.expended:
            return link.MAV_RESULT_DENIED
        if not base_mode & link.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return link.MAV_RESULT_UNSUPPORTED
        try:
            mode = link.PlaneMode(custom_mode)
        except ValueError:
            return link.MAV_RESULT_UNSUPPORTED
        if mode not in FLYABLE_MODES:
            return link.MAV_RESULT_UNSUPPORTED
        if mode == link.PlaneMode.AUTO and self.mission.current_seq == 0:
            self.mission.current_seq = 1 if self.mission.count > 1 else 0
        if mode == link.PlaneMode.GUIDED:
            self._guided_target = None
        self._enter_mode(mode)
        return link.MAV_RESULT_ACCEPTED

    def _set_interval(self: SimVehicle, msg_id: float, interval_us: float) -> int:
        name = message_name(msg_id)
        if name is None or not math.isfinite(interval_us):
            return link.MAV_RESULT_DENIED
        if interval_us < 0:
            self._intervals.pop(name, None)
            self._due.pop(name, None)
            return link.MAV_RESULT_ACCEPTED
        if interval_us == 0:
            default = default_intervals(self.config.telemetry_hz)
            if name not in default:
                self._intervals.pop(name, None)
                self._due.pop(name, None)
                return link.MAV_RESULT_ACCEPTED
            interval_s = default[name]
        else:
            interval_s = max(interval_us / 1e6, self.nav_period_s)
        if name not in STREAMABLE:
            return link.MAV_RESULT_DENIED
        self._intervals[name] = interval_s
        self._due[name] = self.sim_time_s
        return link.MAV_RESULT_ACCEPTED

    def _change_speed(self: SimVehicle, speed_m_s: float) -> bool:
        if not math.isfinite(speed_m_s) or speed_m_s <= 0:
            return speed_m_s == -1 or speed_m_s == 0  # "no change" is accepted
        lo, hi = self.params["AIRSPEED_MIN"], self.params["AIRSPEED_MAX"]
        self.target_airspeed_m_s = min(hi, max(lo, float(speed_m_s)))
        self.pilot.hold(airspeed_m_s=self.target_airspeed_m_s)
        return True
