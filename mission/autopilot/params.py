"""The few ArduPlane parameters the simulated autopilot has: specs, defaults, PARAM_REQUEST_*/PARAM_SET answers."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

from mission import link

if TYPE_CHECKING:
    from mission.autopilot.loop import SimVehicle

# ArduPlane defaults for the few parameters this vehicle has
WP_RADIUS_DEFAULT_M = 90.0
WP_LOITER_RAD_DEFAULT_M = 60.0
ALT_HOLD_RTL_DEFAULT_CM = 10000.0


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One parameter: its name and the range PARAM_SET may set it to (read-only ones never change)."""

    name: str
    low: float
    high: float
    read_only: bool = False


PARAM_SPECS = (
    ParamSpec("SYSID_THISMAV", 1, 254, read_only=True),  # set with --sysid
    ParamSpec("WP_RADIUS", 1, 32767),  # m: acceptance radius when an item's param2 is 0
    ParamSpec("WP_LOITER_RAD", -32767, 32767),  # m: loiter radius (negative: counter-clockwise)
    ParamSpec("AIRSPEED_CRUISE", 5, 400),  # m/s: target (true) airspeed of AUTO, LOITER, RTL, GUIDED
    ParamSpec("AIRSPEED_MIN", 5, 400),  # m/s: DO_CHANGE_SPEED is clamped to [MIN, MAX]
    ParamSpec("AIRSPEED_MAX", 5, 400),
    ParamSpec("ALT_HOLD_RTL", -1, 1_000_000),  # cm above home for RTL; -1: keep the current altitude
)


def default_params(sysid: int, cruise_m_s: float, loiter_radius_m: float | None, min_tas_m_s: float | None,
                   max_tas_m_s: float | None) -> dict[str, float]:
    """The parameters at start: the aircraft's loiter radius and airspeed envelope where it has them."""
    return {
        "SYSID_THISMAV": float(sysid),
        "WP_RADIUS": WP_RADIUS_DEFAULT_M,
        "WP_LOITER_RAD": float(loiter_radius_m or WP_LOITER_RAD_DEFAULT_M),
        "AIRSPEED_CRUISE": float(cruise_m_s),
        "AIRSPEED_MIN": float(min_tas_m_s or 0.7 * cruise_m_s),
        "AIRSPEED_MAX": float(max_tas_m_s or 1.3 * cruise_m_s),
        "ALT_HOLD_RTL": ALT_HOLD_RTL_DEFAULT_CM,
    }


def finite_int(value: float, default: int = 0) -> int:
    """`value` rounded to an int, or `default` when it is NaN, infinite or beyond 32 bits (hostile input)."""
    if not math.isfinite(value) or abs(value) >= 2**31:
        return default
    return round(value)


def _index(name: str) -> int:
    return next((i for i, p in enumerate(PARAM_SPECS) if p.name == name), -1)


class Parameters:
    """SimVehicle's parameter micro-service: list, read, set (a mixin of SimVehicle)."""

    def _on_param_request_list(self: SimVehicle, peer: int) -> None:
        for i in range(len(PARAM_SPECS)):
            self._send_param(i, peer)

    def _on_param_request_read(self: SimVehicle, read: link.ParamReadView, peer: int) -> None:
        idx = read.index
        if idx < 0:
            idx = _index(read.name)
        if 0 <= idx < len(PARAM_SPECS):
            self._send_param(idx, peer)

    def _send_param(self: SimVehicle, index: int, peer: int | None) -> None:
        spec = PARAM_SPECS[index]
        self._send(link.message("PARAM_VALUE", param_id=spec.name.encode(), param_value=self.params[spec.name],
                                param_type=link.MAV_PARAM_TYPE_REAL32, param_count=len(PARAM_SPECS),
                                param_index=index), peer)

    def _on_param_set(self: SimVehicle, param: link.ParamSetView, peer: int) -> None:
        name = param.name
        idx = _index(name)
        if idx < 0:
            self._statustext(link.MAV_SEVERITY_WARNING, f"Unknown parameter {name[:16]}")
            return
        spec = PARAM_SPECS[idx]
        value = param.value
        if not spec.read_only and math.isfinite(value) and spec.low <= value <= spec.high:
            self.params[name] = value
            if name == "AIRSPEED_CRUISE":
                self.target_airspeed_m_s = value
                self.pilot.hold(airspeed_m_s=value)
        # ArduPilot answers every PARAM_SET with the value now in force
        self._send_param(idx, peer)
