"""Typed views of the MAVLink messages avops reads: units in the names, the wire's scaled integers converted once."""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable
from typing import Any

from mission.link.mavlink import MAV_FRAME_GLOBAL, MAV_MISSION_TYPE_MISSION, MAV_MODE_FLAG_SAFETY_ARMED, Message

__all__ = [
    "CommandView", "HeartbeatView", "PositionView", "AttitudeView", "ClockView", "AirDataView",
    "HomeView", "MissionSeqView", "TextView", "ParamView", "ParamReadView", "ParamSetView",
    "SetModeView", "MissionListView", "MissionCountView", "MissionRequestView", "MissionAckView", "MissionItemView",
    "CommandAckView",
    "View", "VIEWS", "view_of",
]


@dataclasses.dataclass(frozen=True, slots=True)
class CommandView:
    """A COMMAND_LONG or COMMAND_INT read as one typed command (the position in degrees and metres, either way).

    COMMAND_INT carries the position as 1e-7 degree integers in x, y and its own frame; COMMAND_LONG as floats in
    param5..7, in MAV_FRAME_GLOBAL.
    """

    command: int
    params: tuple[float, float, float, float]  # param1..param4
    lat_deg: float
    lon_deg: float
    alt_m: float
    frame: int
    src_system: int
    src_component: int

    @classmethod
    def of(cls, msg: Message) -> CommandView:
        """The command `msg` (a COMMAND_LONG or COMMAND_INT) carries."""
        params = (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4))
        if msg.get_type() == "COMMAND_INT":
            lat, lon, alt, frame = int(msg.x) / 1e7, int(msg.y) / 1e7, float(msg.z), int(msg.frame)
        else:
            lat, lon, alt, frame = float(msg.param5), float(msg.param6), float(msg.param7), MAV_FRAME_GLOBAL
        return cls(int(msg.command), params, lat, lon, alt, frame, msg.get_srcSystem(), msg.get_srcComponent())


# ----------------------------------------------------------------------------------------------
# Typed views of the messages avops reads (units in the names; the wire's scaled integers converted once, here)


def _text(value: Any) -> str:
    # a char[] field: pymavlink gives str or bytes; trailing NULs are padding
    if isinstance(value, (bytes, bytearray)):
        value = bytes(value).decode("utf-8", "replace")
    return str(value).rstrip("\x00")


@dataclasses.dataclass(frozen=True, slots=True)
class HeartbeatView:
    """HEARTBEAT: who sends it (ids, vehicle type, autopilot), its mode and state."""

    src_system: int
    src_component: int
    vehicle_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @classmethod
    def of(cls, msg: Message) -> HeartbeatView:
        return cls(msg.get_srcSystem(), msg.get_srcComponent(), int(msg.type), int(msg.autopilot), int(msg.base_mode),
                   int(msg.custom_mode), int(msg.system_status))


@dataclasses.dataclass(frozen=True, slots=True)
class PositionView:
    """GLOBAL_POSITION_INT: the fused position (AMSL and above home), heading (None: unknown) and velocity (NED)."""

    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    relative_alt_m: float
    heading_deg: float | None
    north_m_s: float
    east_m_s: float
    down_m_s: float = 0.0

    @classmethod
    def of(cls, msg: Message) -> PositionView:
        return cls(int(msg.time_boot_ms), msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0, msg.relative_alt / 1000.0,
                   None if msg.hdg == 65535 else msg.hdg / 100.0, msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0)


@dataclasses.dataclass(frozen=True, slots=True)
class AttitudeView:
    """ATTITUDE: the bank angle avops shows (and the clock it was taken at)."""

    time_boot_ms: int
    roll_rad: float

    @classmethod
    def of(cls, msg: Message) -> AttitudeView:
        return cls(int(msg.time_boot_ms), float(msg.roll))


@dataclasses.dataclass(frozen=True, slots=True)
class ClockView:
    """SYSTEM_TIME: the autopilot's clock since boot."""

    time_boot_ms: int

    @classmethod
    def of(cls, msg: Message) -> ClockView:
        return cls(int(msg.time_boot_ms))


@dataclasses.dataclass(frozen=True, slots=True)
class AirDataView:
    """VFR_HUD: airspeed and groundspeed."""

    airspeed_m_s: float
    groundspeed_m_s: float

    @classmethod
    def of(cls, msg: Message) -> AirDataView:
        return cls(float(msg.airspeed), float(msg.groundspeed))


@dataclasses.dataclass(frozen=True, slots=True)
class HomeView:
    """HOME_POSITION: where the autopilot's home is (AMSL)."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    @classmethod
    def of(cls, msg: Message) -> HomeView:
        return cls(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)


@dataclasses.dataclass(frozen=True, slots=True)
class MissionSeqView:
    """MISSION_CURRENT or MISSION_SET_CURRENT (`reached` False: the current item, as reported or asked for) or
    MISSION_ITEM_REACHED (True: an item just reached)."""

    seq: int
    reached: bool

    @classmethod
    def of(cls, msg: Message) -> MissionSeqView:
        return cls(int(msg.seq), msg.get_type() == "MISSION_ITEM_REACHED")


@dataclasses.dataclass(frozen=True, slots=True)
class TextView:
    """STATUSTEXT: one line of the autopilot's text."""

    text: str

    @classmethod
    def of(cls, msg: Message) -> TextView:
        return cls(_text(msg.text))


def _param_name(raw: Any) -> str:
    # a param_id: 16 characters, NUL-terminated when shorter
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).split(b"\0", 1)[0].decode("ascii", errors="replace")
    return str(raw).strip()


@dataclasses.dataclass(frozen=True, slots=True)
class ParamView:
    """PARAM_VALUE: one parameter, its index and how many there are."""

    name: str
    value: float
    index: int
    count: int

    @classmethod
    def of(cls, msg: Message) -> ParamView:
        return cls(_param_name(msg.param_id), float(msg.param_value), int(msg.param_index), int(msg.param_count))


@dataclasses.dataclass(frozen=True, slots=True)
class ParamReadView:
    """PARAM_REQUEST_READ: a parameter asked for by index (>= 0) or else by name."""

    name: str
    index: int

    @classmethod
    def of(cls, msg: Message) -> ParamReadView:
        return cls(_param_name(msg.param_id), int(msg.param_index))


@dataclasses.dataclass(frozen=True, slots=True)
class ParamSetView:
    """PARAM_SET: a parameter to set."""

    name: str
    value: float

    @classmethod
    def of(cls, msg: Message) -> ParamSetView:
        return cls(_param_name(msg.param_id), float(msg.param_value))


@dataclasses.dataclass(frozen=True, slots=True)
class SetModeView:
    """SET_MODE: the mode asked for."""

    base_mode: int
    custom_mode: int

    @classmethod
    def of(cls, msg: Message) -> SetModeView:
        return cls(int(msg.base_mode), int(msg.custom_mode))


@dataclasses.dataclass(frozen=True, slots=True)
class MissionListView:
    """MISSION_REQUEST_LIST or MISSION_CLEAR_ALL: a request about a whole list of one mission type."""

    mission_type: int

    @classmethod
    def of(cls, msg: Message) -> MissionListView:
        return cls(int(getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)))


@dataclasses.dataclass(frozen=True, slots=True)
class MissionCountView:
    """MISSION_COUNT: how many items a mission transfer carries."""

    count: int
    mission_type: int

    @classmethod
    def of(cls, msg: Message) -> MissionCountView:
        return cls(int(msg.count), int(getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)))


@dataclasses.dataclass(frozen=True, slots=True)
class MissionRequestView:
    """MISSION_REQUEST_INT or MISSION_REQUEST (`int_items` False: the sender wants MISSION_ITEM, float degrees)."""

    seq: int
    mission_type: int
    int_items: bool

    @classmethod
    def of(cls, msg: Message) -> MissionRequestView:
        return cls(int(msg.seq), int(getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)),
                   msg.get_type() == "MISSION_REQUEST_INT")


@dataclasses.dataclass(frozen=True, slots=True)
class MissionAckView:
    """MISSION_ACK: a transfer's result (MAV_MISSION_RESULT)."""

    result: int
    mission_type: int

    @classmethod
    def of(cls, msg: Message) -> MissionAckView:
        return cls(int(msg.type), int(getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)))


@dataclasses.dataclass(frozen=True, slots=True)
class MissionItemView:
    """MISSION_ITEM_INT or MISSION_ITEM as sent, its position in 1e-7 degree either way (MISSION_ITEM's float
    degrees scaled, not rounded: a receiver checks them, infinite or NaN as they may be)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple[float, float, float, float]  # param1..param4
    x_e7: float
    y_e7: float
    z: float
    mission_type: int

    @classmethod
    def of(cls, msg: Message) -> MissionItemView:
        scale = 1.0 if msg.get_type() == "MISSION_ITEM_INT" else 1e7
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue),
                   (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)),
                   float(msg.x) * scale, float(msg.y) * scale, float(msg.z),
                   int(getattr(msg, "mission_type", MAV_MISSION_TYPE_MISSION)))


@dataclasses.dataclass(frozen=True, slots=True)
class CommandAckView:
    """COMMAND_ACK: the command answered and its result (MAV_RESULT)."""

    command: int
    result: int

    @classmethod
    def of(cls, msg: Message) -> CommandAckView:
        return cls(int(msg.command), int(msg.result))


View = typing.Union[HeartbeatView, PositionView, AttitudeView, ClockView, AirDataView, HomeView, MissionSeqView,
                    TextView, ParamView, ParamReadView, ParamSetView, SetModeView, MissionListView, MissionCountView,
                    MissionRequestView, MissionAckView, MissionItemView, CommandAckView, CommandView]
#: The typed view of each message avops reads, by message name.
VIEWS: dict[str, Callable[[Message], View]] = {
    "HEARTBEAT": HeartbeatView.of, "GLOBAL_POSITION_INT": PositionView.of, "ATTITUDE": AttitudeView.of,
    "SYSTEM_TIME": ClockView.of, "VFR_HUD": AirDataView.of, "HOME_POSITION": HomeView.of,
    "MISSION_CURRENT": MissionSeqView.of, "MISSION_ITEM_REACHED": MissionSeqView.of, "STATUSTEXT": TextView.of,
    "PARAM_VALUE": ParamView.of, "MISSION_COUNT": MissionCountView.of, "MISSION_REQUEST": MissionRequestView.of,
    "MISSION_REQUEST_INT": MissionRequestView.of, "MISSION_ACK": MissionAckView.of, "MISSION_ITEM": MissionItemView.of,
    "MISSION_ITEM_INT": MissionItemView.of, "COMMAND_ACK": CommandAckView.of, "COMMAND_LONG": CommandView.of,
    "COMMAND_INT": CommandView.of, "PARAM_REQUEST_READ": ParamReadView.of, "PARAM_SET": ParamSetView.of,
    "SET_MODE": SetModeView.of, "MISSION_REQUEST_LIST": MissionListView.of, "MISSION_CLEAR_ALL": MissionListView.of,
    "MISSION_SET_CURRENT": MissionSeqView.of,
}


def view_of(msg: Message) -> View | None:
    """`msg` as its typed view; None for a message avops does not read."""
    make = VIEWS.get(msg.get_type())
    return None if make is None else make(msg)
