"""pymavlink's one wrapper: the MAVLink constants avops uses, MavCmd, PlaneMode, messages, the encoder and parser."""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import logging
import operator
import struct
import time
from collections.abc import Callable, Sequence
import typing
from typing import Any

# pymavlink's MAVLink 2 dialect module (MAVLink 2 whatever mavutil's MAVLINK20 says: avops never uses mavutil)
from pymavlink.dialects.v20 import ardupilotmega as _dialect

# The MAVLink constants avops uses, re-exported so that no other module imports pymavlink
# (``link.MAV_CMD_NAV_WAYPOINT``); a name needed elsewhere is added here.
from pymavlink.dialects.v20.ardupilotmega import (  # noqa: F401
    MAVLINK_MSG_ID_ATTITUDE, MAVLINK_MSG_ID_AUTOPILOT_VERSION, MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    MAVLINK_MSG_ID_GPS_RAW_INT, MAVLINK_MSG_ID_HEARTBEAT, MAVLINK_MSG_ID_HOME_POSITION,
    MAVLINK_MSG_ID_MISSION_CURRENT, MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, MAVLINK_MSG_ID_PARAM_VALUE,
    MAVLINK_MSG_ID_SET_MODE, MAVLINK_MSG_ID_SYSTEM_TIME, MAVLINK_MSG_ID_SYS_STATUS, MAVLINK_MSG_ID_VFR_HUD,
    MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_INVALID, MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_DIGICAM_CONTROL, MAV_CMD_DO_FLIGHTTERMINATION, MAV_CMD_DO_JUMP, MAV_CMD_DO_REPOSITION,
    MAV_CMD_DO_SET_MISSION_CURRENT, MAV_CMD_DO_SET_MODE, MAV_CMD_GET_HOME_POSITION, MAV_CMD_MISSION_START,
    MAV_CMD_NAV_LAND, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LOITER_TURNS, MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_MESSAGE, MAV_CMD_SET_MESSAGE_INTERVAL, MAV_COMP_ID_AUTOPILOT1, MAV_COMP_ID_MISSIONPLANNER,
    MAV_DATA_STREAM_ALL, MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_LOCAL_NED, MAV_FRAME_MISSION, MAV_MISSION_ACCEPTED, MAV_MISSION_DENIED, MAV_MISSION_INVALID,
    MAV_MISSION_INVALID_PARAM1, MAV_MISSION_INVALID_PARAM2, MAV_MISSION_INVALID_PARAM3, MAV_MISSION_INVALID_PARAM4,
    MAV_MISSION_INVALID_PARAM5_X, MAV_MISSION_INVALID_PARAM6_Y, MAV_MISSION_INVALID_PARAM7,
    MAV_MISSION_INVALID_SEQUENCE, MAV_MISSION_NO_SPACE, MAV_MISSION_OPERATION_CANCELLED, MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_RALLY, MAV_MISSION_UNSUPPORTED,
    MAV_MISSION_UNSUPPORTED_FRAME, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_MANUAL_INPUT_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED, MAV_MODE_FLAG_STABILIZE_ENABLED,
    MAV_PARAM_TYPE_REAL32, MAV_PROTOCOL_CAPABILITY_COMMAND_INT, MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION,
    MAV_PROTOCOL_CAPABILITY_MAVLINK2, MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT, MAV_PROTOCOL_CAPABILITY_MISSION_INT,
    MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_FAILED,
    MAV_RESULT_IN_PROGRESS, MAV_RESULT_UNSUPPORTED, MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO, MAV_SEVERITY_WARNING,
    MAV_STATE_ACTIVE, MAV_STATE_FLIGHT_TERMINATION, MAV_STATE_STANDBY, MAV_SYS_STATUS_AHRS,
    MAV_SYS_STATUS_SENSOR_3D_ACCEL, MAV_SYS_STATUS_SENSOR_3D_GYRO, MAV_SYS_STATUS_SENSOR_3D_MAG,
    MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE, MAV_SYS_STATUS_SENSOR_GPS,
    MAV_TYPE_FIXED_WING, MAV_TYPE_GCS, MISSION_STATE_ACTIVE, MISSION_STATE_COMPLETE, MISSION_STATE_NO_MISSION,
    MISSION_STATE_PAUSED, PLANE_MODE_AUTO, PLANE_MODE_RTL,
)

from logs.topics import Direction
from mission.errors import MissionError

log = logging.getLogger(__name__)

MAVLINK_SIGNATURE_BLOCK_LEN = 13
#: MAVLink 2 signing timestamps count 10 us units from this epoch (2015-01-01T00:00:00Z).
SIGNING_EPOCH_UNIX_S = 1420070400
#: The system/component ids a ground station uses by convention.
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = _dialect.MAV_COMP_ID_MISSIONPLANNER


class PlaneMode(enum.IntEnum):
    """ArduPlane's custom mode numbers (HEARTBEAT.custom_mode, DO_SET_MODE param2)."""

    MANUAL = 0
    CIRCLE = 1
    STABILIZE = 2
    TRAINING = 3
    ACRO = 4
    FLY_BY_WIRE_A = 5
    FLY_BY_WIRE_B = 6
    CRUISE = 7
    AUTOTUNE = 8
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    AVOID_ADSB = 14
    GUIDED = 15
    INITIALISING = 16


class MavCmd(enum.IntEnum):
    """The MAV_CMD values avops sends, flies or answers: the one definition (numbers from pymavlink's dialect).

    `link.MAV_CMD_*` (pymavlink's own constants, re-exported above) are the same numbers for the ground side's
    callers that have not moved to MavCmd yet.
    """

    NAV_WAYPOINT = _dialect.MAV_CMD_NAV_WAYPOINT
    NAV_LOITER_UNLIM = _dialect.MAV_CMD_NAV_LOITER_UNLIM
    NAV_LOITER_TURNS = _dialect.MAV_CMD_NAV_LOITER_TURNS
    NAV_LOITER_TIME = _dialect.MAV_CMD_NAV_LOITER_TIME
    NAV_RETURN_TO_LAUNCH = _dialect.MAV_CMD_NAV_RETURN_TO_LAUNCH
    NAV_LAND = _dialect.MAV_CMD_NAV_LAND
    NAV_TAKEOFF = _dialect.MAV_CMD_NAV_TAKEOFF
    DO_JUMP = _dialect.MAV_CMD_DO_JUMP
    DO_CHANGE_SPEED = _dialect.MAV_CMD_DO_CHANGE_SPEED
    DO_SET_MODE = _dialect.MAV_CMD_DO_SET_MODE
    DO_DIGICAM_CONTROL = _dialect.MAV_CMD_DO_DIGICAM_CONTROL
    DO_FLIGHTTERMINATION = _dialect.MAV_CMD_DO_FLIGHTTERMINATION
    DO_SET_MISSION_CURRENT = _dialect.MAV_CMD_DO_SET_MISSION_CURRENT
    DO_REPOSITION = _dialect.MAV_CMD_DO_REPOSITION
    COMPONENT_ARM_DISARM = _dialect.MAV_CMD_COMPONENT_ARM_DISARM
    GET_HOME_POSITION = _dialect.MAV_CMD_GET_HOME_POSITION
    MISSION_START = _dialect.MAV_CMD_MISSION_START
    SET_MESSAGE_INTERVAL = _dialect.MAV_CMD_SET_MESSAGE_INTERVAL
    REQUEST_MESSAGE = _dialect.MAV_CMD_REQUEST_MESSAGE
    REQUEST_AUTOPILOT_CAPABILITIES = _dialect.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES


class LinkError(MissionError):
    """Raised when a MAVLink link cannot be opened, is closed, or a message cannot be built."""

    exit_code = 1


class LinkAddressError(LinkError):
    """Raised when a link address or signing key is malformed; the message quotes it."""

    exit_code = 2


class LinkClosedError(LinkError):
    """Raised when the remote end of a client link has closed it."""


class Outcome(str, enum.Enum):
    """What happened to a packet a tap sees."""

    OK = "ok"  # sent, or received and delivered
    DROPPED = "dropped"  # dropped by the simulated loss
    REJECTED = "rejected"  # unsigned or wrongly signed while signing is on
    BAD = "bad"  # not a MAVLink packet: bad CRC, bad length, unknown message id


@dataclasses.dataclass(frozen=True)
class PacketRecord:
    """One packet as a tap sees it: raw bytes and, when decodable, its name and fields.

    `fields` holds the decoded field values (strings decoded, arrays as lists); it is empty for
    packets that could not be decoded. `wall_time_ns` is `time.time_ns()` when it was handled.
    """

    direction: Direction
    outcome: Outcome
    wall_time_ns: int
    raw: bytes
    name: str
    msg_id: int
    src_system: int
    src_component: int
    seq: int
    signed: bool
    fields: dict[str, Any]
    peer: int
    reason: str = ""


@dataclasses.dataclass(frozen=True)
class LinkStats:
    """Counters of a link since it was opened."""

    sent: int
    received: int
    dropped_tx: int
    dropped_rx: int
    signature_rejected: int
    bad_packets: int
    bytes_sent: int
    bytes_received: int
    peers: int
    tx_overflow_bytes: int
    clients_closed: int  # clients closed (or UDP senders forgotten) for sending no valid frame, or to make room
    accept_errors: int  # accept() failures (EMFILE, ...)


Tap = Callable[[PacketRecord], None]
Message = Any  # a pymavlink message object: msg.get_type(), msg.to_dict(), fields as attributes


class Received(typing.NamedTuple):
    """A message a Link delivered and where it came from (kept beside pymavlink's object, never on it).

    A NamedTuple rather than a frozen dataclass: one is built per received message, on the telemetry path.
    """

    msg: Message
    peer: int  # the id of the peer it came from (`Link.peer_ids`, `Link.send`'s `peer`)
    signed: bool  # it carried a valid signature (checked by this link; False when signing is off)


# ----------------------------------------------------------------------------------------------
# Message factory


_BY_NAME: dict[str, type] = {cls.msgname: cls for cls in _dialect.mavlink_map.values()}


def message_names() -> list[str]:
    """Every message name this dialect (ardupilotmega, MAVLink 2) knows, sorted."""
    return sorted(_BY_NAME)


def message(name: str, **fields: Any) -> Message:
    """Build the message `name` (e.g. "MISSION_ITEM_INT") from keyword fields; missing fields are 0.

    Raises LinkError for an unknown name or field, naming what was expected.
    """
    spec = _SPECS.get(name)
    if spec is None:
        spec = _message_spec(name)
    cls, index, defaults = spec
    args = list(defaults)
    try:
        for fname, value in fields.items():
            args[index[fname]] = value
    except KeyError:
        unknown = sorted(set(fields) - set(index))
        raise LinkError(f"message {name}: unknown field(s) {unknown}; expected some of {cls.fieldnames}") from None
    try:
        return cls(*args)
    except (TypeError, ValueError) as exc:
        raise LinkError(f"message {name}: {exc}") from exc


_SPECS: dict[str, tuple[type, dict[str, int], tuple[Any, ...]]] = {}


def _message_spec(name: str) -> tuple[type, dict[str, int], tuple[Any, ...]]:
    """The class, field positions and zero defaults of message `name` (cached: message() is on the hot path)."""
    cls = _BY_NAME.get(name)
    if cls is None:
        raise LinkError(f"unknown MAVLink message {name!r}")
    defaults: list[Any] = []
    for ftype, alen in zip(cls.fieldtypes, _array_lengths(cls)):
        if ftype == "char":
            defaults.append(b"")
        elif alen:
            defaults.append((0,) * alen)
        else:
            defaults.append(0)
    spec = (cls, {f: i for i, f in enumerate(cls.fieldnames)}, tuple(defaults))
    _SPECS[name] = spec
    return spec


def _array_lengths(cls: type) -> list[int]:
    # array_lengths is in wire (ordered) order; map it to fieldnames order
    by_field = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    return [by_field[f] for f in cls.fieldnames]


def fields_of(msg: Message) -> dict[str, Any]:
    """The decoded fields of a message as a plain dict (strings as str, arrays as lists)."""
    out: dict[str, Any] = {}
    for fname in msg.get_fieldnames():
        value = getattr(msg, fname)
        if isinstance(value, (bytes, bytearray)):
            value = bytes(value).decode("utf-8", errors="replace")
        out[fname] = value
    return out


def enum_name(enum_type: str, value: int) -> str:
    """The name of `value` in the MAVLink enum `enum_type` (e.g. ("MAV_CMD", 16) -> "MAV_CMD_NAV_WAYPOINT")."""
    entries = _dialect.enums.get(enum_type)
    if entries is None or value not in entries:
        return f"{enum_type}({value})"
    return entries[value].name


def mode_name(custom_mode: int) -> str:
    """ArduPlane's name for a custom mode number (e.g. 10 -> "AUTO")."""
    try:
        return PlaneMode(custom_mode).name
    except ValueError:
        return f"MODE({custom_mode})"


def parse_signing_key(text: str) -> bytes:
    """A 32-byte MAVLink 2 signing key from 64 hexadecimal digits; LinkAddressError otherwise."""
    cleaned = text.strip()
    try:
        key = bytes.fromhex(cleaned)
    except ValueError as exc:
        raise LinkAddressError(f"--signing-key: expected 64 hexadecimal digits, found {text!r}") from exc
    if len(key) != 32:
        raise LinkAddressError(f"--signing-key: expected 32 bytes (64 hex digits), found {len(key)} bytes")
    return key


def signing_timestamp_now() -> int:
    """The current MAVLink 2 signing timestamp (10 us units since 2015-01-01 UTC)."""
    return int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000)


def decode_packets(raw: bytes) -> list[Message]:
    """Decode a byte string of unsigned MAVLink packets (for tests and tools); bad bytes are skipped."""
    mav = _dialect.MAVLink(None)
    mav.robust_parsing = True
    out = mav.parse_buffer(raw) or []
    return [m for m in out if m.get_type() != "BAD_DATA" and not m.get_type().startswith("UNKNOWN")]


class _FastSpec:
    """What encoding one message class needs, precomputed: its wire-order getter, struct, CRC extra."""

    __slots__ = ("get", "pack", "crc_extra", "msg_id_low", "msg_id_high")

    def __init__(self, cls: type) -> None:
        self.get = operator.attrgetter(*cls.ordered_fieldnames)
        self.pack = cls.unpacker.pack
        self.crc_extra = bytes([cls.crc_extra])
        self.msg_id_low = cls.id & 0xFFFF
        self.msg_id_high = cls.id >> 16


def _fast_spec(cls: type) -> _FastSpec | None:
    # only messages without arrays or strings (the telemetry streams): pymavlink packs those
    # through per-class special cases; single-field messages get no tuple from attrgetter
    if any(cls.array_lengths) or "char" in cls.fieldtypes or len(cls.fieldnames) < 2:
        return None
    return _FastSpec(cls)


_FAST: dict[type, _FastSpec | None] = {}
_VALUES: dict[str, tuple[_FastSpec, dict[str, int], tuple[Any, ...]] | None] = {}


def _values_spec(name: str) -> tuple[_FastSpec, dict[str, int], tuple[Any, ...]] | None:
    cls = _BY_NAME.get(name)
    spec = _fast_spec(cls) if cls is not None else None
    if spec is None:
        return None
    order = list(cls.ordered_fieldnames)
    return spec, {f: order.index(f) for f in cls.fieldnames}, (0,) * len(order)
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGN_TAIL = struct.Struct("<BQ")


class Encoder:
    """Encodes messages to MAVLink 2 bytes with one source id, sequence and signing state.

    The streamed telemetry messages (no arrays, no strings) are packed here directly, byte for
    byte what pymavlink's `pack` gives (tests/test_link.py checks every such message type) at about
    a third of its cost; the others go through pymavlink.
    """

    def __init__(self, src_system: int, src_component: int, signing_key: bytes | None = None, link_id: int = 0):
        self._mav = _dialect.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self._key = signing_key
        self._link_id = link_id
        if signing_key is not None:
            self._mav.signing.secret_key = signing_key
            self._mav.signing.sign_outgoing = True
            self._mav.signing.link_id = link_id
            self._mav.signing.timestamp = signing_timestamp_now()

    @property
    def src_system(self) -> int:
        return self._mav.srcSystem

    @property
    def src_component(self) -> int:
        return self._mav.srcComponent

    def follow_timestamp(self, timestamp: int) -> None:
        """Sign from above `timestamp` on (an accepted incoming timestamp: the spec's rule)."""
        if self._key is not None:
            self._mav.signing.timestamp = max(self._mav.signing.timestamp, timestamp + 1)

    def encode(self, msg: Message) -> bytes:
        """The wire bytes of `msg` (advances the sequence number and signing timestamp)."""
        mav = self._mav
        if self._key is not None:
            # keep the signing clock at least at wall time; every signed packet adds 1
            mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp_now())
        cls = type(msg)
        spec = _FAST.get(cls, False)
        if spec is False:
            spec = _FAST[cls] = _fast_spec(cls)
        if spec is None:
            raw = msg.pack(mav)
        else:
            raw = self._pack(spec, msg)
        mav.seq = (mav.seq + 1) % 256
        return raw

    def _pack(self, spec: _FastSpec, msg: Message) -> bytes:
        return self._pack_values(spec, spec.get(msg))

    def encode_values(self, name: str, fields: dict[str, Any]) -> bytes | None:
        """The wire bytes of message `name` with `fields` (others 0) without building a message object;
        None when `name` is not one this encoder packs itself (arrays, strings): use `encode`."""
        fast = _VALUES.get(name, False)
        if fast is False:
            fast = _VALUES[name] = _values_spec(name)
        if fast is None:
            return None
        spec, wire_index, defaults = fast
        values = list(defaults)
        try:
            for fname, value in fields.items():
                values[wire_index[fname]] = value
        except KeyError:
            return None  # an unknown field: `message` names it
        mav = self._mav
        if self._key is not None:
            mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp_now())
        try:
            raw = self._pack_values(spec, values)
        except struct.error as exc:
            raise LinkError(f"message {name}: {exc}") from exc
        mav.seq = (mav.seq + 1) % 256
        return raw

    def _pack_values(self, spec: _FastSpec, values: Sequence[Any]) -> bytes:
        mav = self._mav
        payload = spec.pack(*values)
        # MAVLink 2 drops trailing zero bytes of the payload (at least one byte stays)
        body = payload.rstrip(b"\0") or payload[:1]
        signed = self._key is not None
        header = _HEADER_V2.pack(0xFD, len(body), 1 if signed else 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                                 spec.msg_id_low, spec.msg_id_high)
        frame = header + body
        crc = _mcrf4xx(frame[1:] + spec.crc_extra)
        frame += _CRC.pack(crc)
        if signed:
            assert self._key is not None
            frame += _SIGN_TAIL.pack(self._link_id, mav.signing.timestamp)[:7]
            frame += hashlib.sha256(self._key + frame).digest()[:6]
            mav.signing.timestamp += 1
        return frame


def _mcrf4xx_slow(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX (MAVLink's X.25 checksum) in Python, when fastcrc is not installed."""
    for b in data:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = (crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)
    return crc


try:
    import fastcrc as _fastcrc

    _mcrf4xx = _fastcrc.crc16.mcrf4xx
except ImportError:  # pragma: no cover - fastcrc is a dependency; keep working without it
    _mcrf4xx = _mcrf4xx_slow


# ----------------------------------------------------------------------------------------------
# Parsing (pymavlink's parser, reached only through these)

#: what pymavlink's parser raises on input robust parsing does not turn into BAD_DATA
PARSE_ERRORS = (_dialect.MAVError, struct.error, ValueError, IndexError, TypeError)


def new_parser() -> Any:
    """A robust MAVLink parser for one stream of bytes (no signing key: links check signatures themselves)."""
    parser = _dialect.MAVLink(None)
    parser.robust_parsing = True
    return parser


def reset_parser(parser: Any) -> None:
    """Drop what `parser` holds and wait for a new frame (after an error robust parsing did not catch)."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = _dialect.HEADER_LEN_V1 + 2


def compact_parser(parser: Any, at_bytes: int) -> None:
    """Free the bytes `parser` has consumed once they pass `at_bytes` (pymavlink frees its buffer only when empty)."""
    if parser.buf_index > at_bytes:
        parser.buf = parser.buf[parser.buf_index:]
        parser.buf_index = 0
