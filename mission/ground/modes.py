"""Flight modes per autopilot flavour: their names, the DO_SET_MODE parameters that select them, how HEARTBEAT shows them."""

from __future__ import annotations

from dataclasses import dataclass

from mission import link as mavlink
from mission.ground.errors import DispatchError
from mission.items import Flavor

# PX4 custom modes: main mode in bits 16-23, sub mode in 24-31 (px4_custom_mode.h)
_PX4_MAIN_AUTO = 4
_PX4_SUB_MISSION = 4
_PX4_MAIN_MANUAL = 1
_PX4_SUB_LOITER = 3
_PX4_SUB_RTL = 5
_PX4_MODES = {"AUTO": (_PX4_MAIN_AUTO, _PX4_SUB_MISSION), "MISSION": (_PX4_MAIN_AUTO, _PX4_SUB_MISSION),
              "LOITER": (_PX4_MAIN_AUTO, _PX4_SUB_LOITER), "RTL": (_PX4_MAIN_AUTO, _PX4_SUB_RTL),
              "MANUAL": (_PX4_MAIN_MANUAL, 0)}
_CUSTOM = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)


@dataclass(frozen=True)
class ModeRequest:
    """A mode to switch to: the DO_SET_MODE parameters, and the HEARTBEAT custom_mode (its `mask`ed bits) showing it."""

    params: tuple[float, ...]
    custom_mode: int
    mask: int | None = None  # PX4: only the main and sub mode bits; ArduPilot: the whole number

    def shown(self, custom_mode: int) -> bool:
        """True when a HEARTBEAT's custom_mode shows this mode."""
        return (custom_mode if self.mask is None else custom_mode & self.mask) == self.custom_mode


def mode_name(flavor: Flavor, custom_mode: int) -> str:
    """The name of a HEARTBEAT custom_mode: ArduPlane's mode name, or PX4(main,sub)."""
    if flavor is Flavor.PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        return f"PX4({main},{sub})"
    return mavlink.mode_name(custom_mode)


def mode_request(flavor: Flavor, vehicle: str, mode: str | int) -> ModeRequest:
    """The request for `mode` (a name: AUTO, LOITER, RTL, GUIDED, MANUAL..., or the autopilot's number) on `flavor`.

    ArduPilot: DO_SET_MODE with ArduPlane's mode numbers. PX4: its main/sub custom modes. DispatchError
    naming `vehicle` for a name the flavour does not have.
    """
    if flavor is Flavor.PX4:
        if isinstance(mode, str):
            if mode.upper() not in _PX4_MODES:
                raise DispatchError(f"vehicle {vehicle}: mode: expected one of {sorted(_PX4_MODES)}, found {mode!r}")
            main, sub = _PX4_MODES[mode.upper()]
        else:
            main, sub = (mode >> 16) & 0xFF, (mode >> 24) & 0xFF
        return ModeRequest((_CUSTOM, float(main), float(sub)), (main << 16) | (sub << 24), 0xFFFF0000)
    if isinstance(mode, str):
        try:
            number = int(mavlink.PlaneMode[mode.upper()])
        except KeyError:
            raise DispatchError(f"vehicle {vehicle}: mode: expected one of {[m.name for m in mavlink.PlaneMode]}, "
                                f"found {mode!r}") from None
    else:
        number = int(mode)
    return ModeRequest((_CUSTOM, float(number)), number)


def auto_mode_params(flavor: Flavor) -> tuple[float, float, float]:
    """DO_SET_MODE params 1-3 that select the mission mode of `flavor`."""
    if flavor is Flavor.PX4:
        return (_CUSTOM, float(_PX4_MAIN_AUTO), float(_PX4_SUB_MISSION))
    return (_CUSTOM, float(mavlink.PlaneMode.AUTO), 0.0)
