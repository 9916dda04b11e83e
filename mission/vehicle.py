"""The simulated autopilot behind `avops vehicle` (a facade: the parts live in mission/autopilot/).

It behaves like ArduPlane where a ground station can tell (HEARTBEAT says MAV_AUTOPILOT_ARDUPILOTMEGA,
ArduPlane mode numbers, mission item 0 is home and reads back as the home position, the mission
protocol with MISSION_REQUEST_INT and MISSION_ACK codes, COMMAND_ACK for every command) and it
flies the aircraft through `dynamics.guidance` (legs, loiters, airspeed and altitude hold).

Time: the vehicle's simulated clock is ``(wall - epoch_unix_s) * speedup`` (simulated seconds since
the epoch, which every vehicle of one run shares). All MAVLink timestamps (time_boot_ms, SYSTEM_TIME)
and message rates are in simulated time; protocol timeouts (mission re-requests) are in wall time,
because the ground station lives in wall time. A vehicle that cannot keep the pace runs flat out,
reports its lag (`AutopilotState.lag_s`, a STATUSTEXT) and catches up; it never drifts silently.

The parts, each importing only those above it: `autopilot.protocol` (the mission micro-service, usable
without a flight model), `autopilot.config` (VehicleConfig, AutopilotState), `autopilot.params`, `autopilot.telemetry` (one field builder per message),
`autopilot.commands`, `autopilot.navigator` (modes and items; navigation states as enums),
`autopilot.approach` (the waypoint approach turn), `autopilot.loop` (SimVehicle: the paced loop).

Public API: `VehicleConfig`, `SimVehicle` (`SimVehicle(config).run()`), `AutopilotState`,
`MissionProtocol`, `VehicleInputError`.
"""

from __future__ import annotations

from mission.autopilot.approach import BANK_RESERVE_DEG
from mission.autopilot.config import DEFAULT_TELEMETRY_HZ, AutopilotState, VehicleConfig, VehicleInputError
from mission.autopilot.loop import SimVehicle
from mission.autopilot.protocol import (
    MAX_MISSION_ITEMS,
    MISSION_RETRY_DEFAULT_S,
    MISSION_TIMEOUT_DEFAULT_S,
    MissionProtocol,
)

__all__ = [
    "BANK_RESERVE_DEG", "DEFAULT_TELEMETRY_HZ", "MAX_MISSION_ITEMS", "MISSION_RETRY_DEFAULT_S",
    "MISSION_TIMEOUT_DEFAULT_S", "AutopilotState", "MissionProtocol", "SimVehicle", "VehicleConfig",
    "VehicleInputError",
]
