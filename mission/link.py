"""MAVLink 2 links over TCP and UDP: the only pymavlink import (encode/decode, signing, seeded loss, taps).

Everything else in avops talks MAVLink through this module:

- `open_link(address, ...)` opens a `Link`: ``tcp:HOST:PORT`` (client), ``tcpin:HOST:PORT`` (listen;
  port 0 picks a free port, see `Link.address`), ``udpin:HOST:PORT`` / ``udp:HOST:PORT`` (bind and
  answer whoever sends), ``udpout:HOST:PORT`` (send there, read the answers on the same socket).
- `message(name, **fields)` builds a message object by its MAVLink name (missing fields are zero);
  `Link.send` encodes it as MAVLink 2 (signed when a key is set) and writes it to every peer.
- `Link.poll(timeout_s)` reads what has arrived without blocking longer than `timeout_s`, and
  returns the decoded messages (pymavlink message objects: ``msg.get_type()``, ``msg.seq``, ...);
  `Link.receive(timeout_s)` returns them as `Received` (the message, the peer it came from, signed or not).
  `Link.recv_match` waits for one message of given types, bounded in time.
- The MAVLink constants avops uses are re-exported here, imported by name from pymavlink's MAVLink 2
  dialect (``link.MAV_CMD_NAV_WAYPOINT``, ``link.MAV_MISSION_ACCEPTED``, ...), so no other module imports pymavlink.
- A tap (`Link.add_tap`) sees every packet sent and received, as raw bytes plus decoded name and
  fields (`PacketRecord`), including those dropped by the simulated loss, rejected for their
  signature or unparseable: the logs recorder records them.
- Helpers: `fields_of(msg)`, `enum_name("MAV_CMD", 16)`,
  `mode_name(10)`, `PlaneMode`, `parse_signing_key(hex)`, `select_links(links, timeout_s)`,
  `decode_packets(raw)`, `message_names()`, `Encoder` (bytes without a socket), `LinkStats`.
- ``Link(..., batch=True)`` queues TCP output until `flush_pending()` / the next `poll()` (one
  system call per burst: the simulated vehicles use it); `loss`/`seed` simulate a lossy radio.

Signing follows the MAVLink 2 spec (SHA-256, 48-bit signature, 10 us timestamps since 2015-01-01);
with a key set, unsigned and wrongly signed packets are not delivered: they are counted
(`LinkStats.signature_rejected`), logged and shown to taps with outcome "rejected". The last accepted
timestamp is kept per stream (link id, system id, component id) for the whole link, across its
connections: a packet not newer than its stream's last is rejected (a replay), as is one more than
`SIGNING_WINDOW_S` ahead of this machine's clock, or a new stream's first packet that far behind it.

A listening link (tcpin) waits with `selectors` (epoll: no 1024-descriptor bound), serves at most
`MAX_CLIENTS` connections, closes one that sends no valid MAVLink frame within `HANDSHAKE_S` of
connecting, and when full closes the oldest such silent one (else the one quiet the longest) to admit
a new client. Accept errors (EMFILE...) free a descriptor that way or pause accepting briefly, and are
logged at most once per `_ACCEPT_LOG_INTERVAL_S`. A udpin link remembers at most `MAX_CLIENTS` senders.
"""

from __future__ import annotations

import dataclasses
import enum
import errno
import hashlib
import logging
import math
import operator
import random
import selectors
import socket
import struct
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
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
# Transport


_RECV_CHUNK = 65536
_COMPACT_AT = 65536
_TX_BUFFER_LIMIT = 4 * 1024 * 1024

#: A listening link serves at most this many TCP connections (a udpin link remembers as many senders).
MAX_CLIENTS = 32
#: A client that has sent no valid MAVLink frame this many seconds after connecting is closed.
HANDSHAKE_S = 5.0
#: How far (seconds) a signed packet's timestamp may be ahead of our clock, and a new stream's behind it.
SIGNING_WINDOW_S = 60.0
_SIGNING_WINDOW = round(SIGNING_WINDOW_S * 100_000)  # in signing timestamp units (10 us): 6,000,000
_LISTEN_BACKLOG = 1024  # a burst of connections waits in the kernel (not in our descriptors), not dropped
_ACCEPTS_PER_POLL = 64  # bounded: under a connection flood the vehicle must go on flying
_ACCEPT_PAUSE_S = 0.25  # out of descriptors with nobody to close: stop watching the listener this long
_ACCEPT_LOG_INTERVAL_S = 10.0  # at most one accept-error line per interval (the rest are counted in it)
# accept() errors that concern one connection only (it went away before we took it): take the next
_ACCEPT_TRANSIENT = {errno.ECONNABORTED, errno.EPROTO, errno.EPERM, errno.ETIMEDOUT, errno.EHOSTUNREACH,
                     errno.ENETUNREACH, errno.ECONNRESET}
_LISTENER = "listener"  # selector data of the listening socket
_UDP = "udp"  # ... and of the UDP socket (peers' sockets carry their _Peer)


class _Peer:
    """One remote end: its socket or UDP address, its parser, its pending output and when it last spoke.

    `valid_s` is the monotonic time of its last valid MAVLink frame (None: none yet); `connected_s` when
    it connected (or was first heard). Only peers that came to us (accepted, or new UDP senders) must
    send a valid frame within HANDSHAKE_S.
    """

    __slots__ = ("ident", "sock", "addr", "parser", "txbuf", "closed", "rejected", "connected_s", "valid_s")

    def __init__(self, ident: int, sock: socket.socket | None, addr: Any):
        self.ident = ident
        self.sock = sock
        self.addr = addr
        # no key for pymavlink: signatures are checked by the link's _SignatureCheck (see there why)
        self.parser = _dialect.MAVLink(None)
        self.parser.robust_parsing = True
        self.txbuf = bytearray()
        self.closed = False
        self.rejected = 0
        self.connected_s = time.monotonic()
        self.valid_s: float | None = None


class _SignatureCheck:
    """Checks incoming MAVLink 2 signatures as the spec says, with one timestamp per stream for a whole link.

    pymavlink's own check (`MAVLink.check_signature`, what a parser with `signing.secret_key` does)
    keeps its stream timestamps in that parser, i.e. per connection here, so a packet captured on one
    connection is accepted again on a new one; it also records a stream's timestamp before verifying
    the signature (a sender without the key could push a stream ahead and lock its owner out) and does
    not bound timestamps from the future. So parsers get no key and every decoded frame comes here.
    """

    __slots__ = ("key", "streams", "highest")

    def __init__(self, key: bytes):
        self.key = key
        self.streams: dict[tuple[int, int, int], int] = {}  # (link id, system, component) -> last timestamp
        self.highest = 0  # the largest timestamp accepted

    def check(self, msg: Message) -> tuple[int, str]:
        """(timestamp, "") when `msg` is correctly signed and newer than its stream's last; (-1, why) otherwise."""
        raw = msg.get_msgbuf()
        if len(raw) < MAVLINK_SIGNATURE_BLOCK_LEN + 12 or raw[0] != 0xFD or not raw[2] & 0x01:
            return -1, "unsigned packet"
        if hashlib.sha256(self.key + bytes(raw[:-6])).digest()[:6] != raw[-6:]:
            return -1, "bad signature (another key, or altered)"
        link_id = raw[-13]
        timestamp = int.from_bytes(raw[-12:-6], "little")
        now = signing_timestamp_now()
        if timestamp > now + _SIGNING_WINDOW:
            return -1, f"timestamp {(timestamp - now) / 100_000:.0f} s in the future (more than {SIGNING_WINDOW_S:g} s)"
        stream = (link_id, msg.get_srcSystem(), msg.get_srcComponent())
        last = self.streams.get(stream)
        if last is None:
            if timestamp < max(now, self.highest) - _SIGNING_WINDOW:
                return -1, f"timestamp of a new stream {stream} more than {SIGNING_WINDOW_S:g} s old"
        elif timestamp <= last:
            return -1, f"timestamp not newer than the last of stream {stream} (a replay)"
        self.streams[stream] = timestamp
        self.highest = max(self.highest, timestamp)
        return timestamp, ""


def _parse_address(address: str) -> tuple[str, str, int]:
    text = address.strip()
    for prefix in ("tcpin:", "tcp:", "udpin:", "udpout:", "udp:"):
        if text.startswith(prefix):
            rest = text[len(prefix):]
            host, sep, port_text = rest.rpartition(":")
            if not sep or not host:
                break
            try:
                port = int(port_text)
            except ValueError:
                break
            if not 0 <= port <= 65535:
                break
            kind = prefix[:-1]
            if kind == "udp":
                kind = "udpin"  # mavutil's convention: udp: binds and listens
            return kind, host, port
    raise LinkAddressError(
        f"link address: expected tcp:HOST:PORT, tcpin:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT or "
        f"udp:HOST:PORT, found {address!r}"
    )


class Link:
    """A MAVLink 2 endpoint over one socket (and, for tcpin, the connections it accepted).

    Not thread-safe: use one link from one thread. Every call returns within its `timeout_s`.
    With ``batch=True`` TCP output waits in a buffer until `flush_pending()` or the next `poll()`.
    """

    def __init__(
        self,
        address: str,
        *,
        src_system: int = GCS_SYSTEM_ID,
        src_component: int = GCS_COMPONENT_ID,
        signing_key: bytes | None = None,
        link_id: int = 0,
        loss: float = 0.0,
        seed: int | None = None,
        connect_timeout_s: float = 10.0,
        tap: Tap | None = None,
        tx_buffer_limit_bytes: int = _TX_BUFFER_LIMIT,
        batch: bool = False,
    ):
        if not 0.0 <= loss <= 1.0:
            raise LinkAddressError(f"loss: expected a probability in [0, 1], found {loss!r}")
        if signing_key is not None and len(signing_key) != 32:
            raise LinkAddressError(f"signing key: expected 32 bytes, found {len(signing_key)}")
        self.kind, host, port = _parse_address(address)
        self._signing_key = signing_key
        self._tx_limit = int(tx_buffer_limit_bytes)
        # batch: TCP output is queued by send() and written by flush_pending() (or the next poll):
        # one system call per burst instead of one per packet
        self._batch = bool(batch)
        self._encoder = Encoder(src_system, src_component, signing_key, link_id)
        self._signature = _SignatureCheck(signing_key) if signing_key is not None else None
        self._loss = float(loss)
        # separate streams so the pattern of drops on one side does not depend on the other's traffic
        self._rng_tx = random.Random(f"{seed}:tx")
        self._rng_rx = random.Random(f"{seed}:rx")
        self._taps: list[Tap] = [tap] if tap is not None else []
        self._subscribers: list[Callable[[Message], None]] = []
        self._peers: dict[int, _Peer] = {}
        self._udp_peers: dict[Any, int] = {}
        self._udp_target: Any = None
        self._next_peer = 1
        self._inbox: deque[Received] = deque()
        self._last: dict[str, Message] = {}
        self._counts = dict.fromkeys(
            ("sent", "received", "dropped_tx", "dropped_rx", "signature_rejected", "bad_packets",
             "bytes_sent", "bytes_received", "tx_overflow_bytes", "clients_closed", "accept_errors"), 0)
        self._closed = False
        self._listener: socket.socket | None = None
        self._udp: socket.socket | None = None
        self._selector = selectors.DefaultSelector()
        # peers that came to us and have sent no valid frame yet, oldest first (closed after HANDSHAKE_S)
        self._silent: dict[int, _Peer] = {}
        self._new_peers: list[int] = []
        self._listen_paused_until: float | None = None
        self._accept_logged_s = -math.inf
        self._accept_unlogged = 0
        try:
            if self.kind == "tcp":
                sock = self._connect_tcp(host, port, connect_timeout_s)
                self._add_peer(sock, (host, port))
                self.address = f"tcp:{host}:{port}"
            elif self.kind == "tcpin":
                lsock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                lsock.bind((host, port))
                lsock.listen(_LISTEN_BACKLOG)
                lsock.setblocking(False)
                self._listener = lsock
                self._selector.register(lsock, selectors.EVENT_READ, _LISTENER)
                self.address = f"tcp:{host}:{lsock.getsockname()[1]}"
            elif self.kind == "udpin":
                usock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                usock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                usock.bind((host, port))
                usock.setblocking(False)
                self._udp = usock
                self._selector.register(usock, selectors.EVENT_READ, _UDP)
                self.address = f"udpin:{host}:{usock.getsockname()[1]}"
            else:  # udpout
                usock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                usock.setblocking(False)
                self._udp = usock
                self._selector.register(usock, selectors.EVENT_READ, _UDP)
                target = (socket.gethostbyname(host), port)
                self._udp_target = target  # never forgotten, however many others send
                self._udp_peers[target] = self._new_peer(None, target).ident
                self.address = f"udpout:{host}:{port}"
        except OSError as exc:
            self.close()
            raise LinkError(f"cannot open {address}: {exc}") from exc

    # -- opening -------------------------------------------------------------------------------

    @staticmethod
    def _connect_tcp(host: str, port: int, timeout_s: float) -> socket.socket:
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.settimeout(max(0.05, min(1.0, deadline - time.monotonic())))
            try:
                sock.connect((host, port))
            except OSError:
                sock.close()
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.05)
                continue
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return sock

    def _new_peer(self, sock: socket.socket | None, addr: Any, came_to_us: bool = False) -> _Peer:
        peer = _Peer(self._next_peer, sock, addr)
        self._next_peer += 1
        self._peers[peer.ident] = peer
        if sock is not None:
            self._selector.register(sock, selectors.EVENT_READ, peer)
        if came_to_us:
            self._silent[peer.ident] = peer
            self._new_peers.append(peer.ident)
            if len(self._new_peers) > 4 * MAX_CLIENTS:  # nobody takes them (a ground link): keep it bounded
                self._new_peers = [i for i in self._new_peers if i in self._peers]
        return peer

    def _add_peer(self, sock: socket.socket, addr: Any, came_to_us: bool = False) -> _Peer:
        peer = self._new_peer(sock, addr, came_to_us)
        log.debug("%s: peer %d connected from %s", getattr(self, "address", "?"), peer.ident, addr)
        return peer

    # -- public API ------------------------------------------------------------------------------

    @property
    def src_system(self) -> int:
        return self._encoder.src_system

    @property
    def src_component(self) -> int:
        return self._encoder.src_component

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def signing(self) -> bool:
        """True when outgoing packets are signed and incoming ones must be."""
        return self._signing_key is not None

    def peer_ids(self) -> list[int]:
        """The ids of the peers currently connected (TCP) or heard from / sent to (UDP)."""
        return [p.ident for p in self._peers.values() if not p.closed]

    def take_new_peers(self) -> list[int]:
        """The ids of the clients that connected (or, UDP, were first heard) since the last call."""
        new, self._new_peers = self._new_peers, []
        return [i for i in new if i in self._peers]

    def add_tap(self, tap: Tap) -> None:
        """Call `tap(PacketRecord)` for every packet sent or received from now on."""
        self._taps.append(tap)

    def subscribe(self, callback: Callable[[Message], None]) -> None:
        """Call `callback(msg)` for every message delivered, before it is queued for `recv`."""
        self._subscribers.append(callback)

    def last(self, name: str) -> Message | None:
        """The latest delivered message of type `name`, or None."""
        return self._last.get(name)

    def stats(self) -> LinkStats:
        """A snapshot of the link's counters."""
        return LinkStats(peers=len(self.peer_ids()), **self._counts)

    def send(self, msg: Message, peer: int | None = None) -> bytes:
        """Encode `msg` and write it to `peer` (an id from `Received.peer` or `peer_ids`) or to every peer; returns the bytes.

        A packet dropped by the simulated loss is still encoded (and tapped as "dropped").
        Raises LinkClosedError when this is a client link whose remote end has closed.
        """
        if self._closed:
            raise LinkClosedError(f"{self.address}: link is closed")
        raw = self._encoder.encode(msg)
        self._counts["sent"] += 1
        dropped = self._loss > 0.0 and self._rng_tx.random() < self._loss
        if self._taps:
            self._tap(Direction.TX, Outcome.DROPPED if dropped else Outcome.OK, raw, msg, peer or 0)
        if dropped:
            self._counts["dropped_tx"] += 1
            return raw
        self._write(raw, peer)
        return raw

    def send_message(self, name: str, peer: int | None = None, **fields: Any) -> bytes:
        """Build the message `name` from `fields` (see `message`) and send it.

        Without taps, the streamed messages are packed straight from `fields` (no message object),
        the same bytes as `send(message(name, **fields))` at about half the cost.
        """
        if not self._taps and not self._closed:
            raw = self._encoder.encode_values(name, fields)
            if raw is not None:
                self._counts["sent"] += 1
                if self._loss > 0.0 and self._rng_tx.random() < self._loss:
                    self._counts["dropped_tx"] += 1
                    return raw
                self._write(raw, peer)
                return raw
        return self.send(message(name, **fields), peer=peer)

    def send_bytes(self, raw: bytes, peer: int | None = None) -> None:
        """Write raw bytes as they are (no encoding, no loss): for fuzzing and relays."""
        if self._closed:
            raise LinkClosedError(f"{self.address}: link is closed")
        self._write(bytes(raw), peer)

    def poll(self, timeout_s: float = 0.0) -> list[Message]:
        """Read what has arrived (waiting at most `timeout_s` when nothing is queued); return new messages.

        Messages left queued by `recv` come first. Subscribers and `last` see every message.
        """
        return [r.msg for r in self.receive(timeout_s)]

    def receive(self, timeout_s: float = 0.0) -> list[Received]:
        """`poll`, each message with the peer it came from and whether it was signed."""
        out = list(self._inbox)
        self._inbox.clear()
        out.extend(self._read(0.0 if out else timeout_s))
        return out

    def recv(self, timeout_s: float = 0.0) -> Message | None:
        """The next delivered message, waiting at most `timeout_s`; None when none arrived."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while not self._inbox:
            remaining = deadline - time.monotonic()
            self._inbox.extend(self._read(max(0.0, remaining)))
            if self._inbox or remaining <= 0:
                break
        return self._inbox.popleft().msg if self._inbox else None

    def recv_match(
        self,
        types: str | Iterable[str] | None = None,
        condition: Callable[[Message], bool] | None = None,
        timeout_s: float = 1.0,
    ) -> Message | None:
        """The next message of one of `types` (all if None) for which `condition` holds, or None at timeout.

        Messages that do not match are discarded (subscribers and `last` still saw them).
        """
        wanted = {types} if isinstance(types, str) else (set(types) if types is not None else None)
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            msg = self.recv(max(0.0, deadline - time.monotonic()))
            if msg is not None:
                if (wanted is None or msg.get_type() in wanted) and (condition is None or condition(msg)):
                    return msg
                continue
            if time.monotonic() >= deadline:
                return None

    def wait_heartbeat(self, timeout_s: float = 10.0, src_system: int | None = None) -> Message | None:
        """The next HEARTBEAT (from `src_system` if given) within `timeout_s`, or None."""
        cond = None if src_system is None else (lambda m: m.get_srcSystem() == src_system)
        return self.recv_match("HEARTBEAT", cond, timeout_s)

    def flush_pending(self) -> None:
        """Write what `send` queued (batch mode) as far as the sockets take it now, without waiting."""
        for p in list(self._peers.values()):
            if p.txbuf:
                self._flush_peer(p)

    def flush(self, timeout_s: float = 1.0) -> bool:
        """Wait until pending TCP output is written (at most `timeout_s`); True when all was written."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            pending = [p for p in self._peers.values() if p.txbuf and p.sock is not None and not p.closed]
            if not pending:
                return True
            for p in pending:
                self._flush_peer(p)
            if time.monotonic() >= deadline:
                return False
            socks = [p.sock for p in pending if p.txbuf and not p.closed]
            if socks:
                with selectors.DefaultSelector() as sel:
                    for sock in socks:
                        sel.register(sock, selectors.EVENT_WRITE)
                    sel.select(min(0.05, max(0.0, deadline - time.monotonic())))

    def fileno_list(self) -> list[int]:
        """The file descriptors to wait on (for `select_links` over several links)."""
        fds = [p.sock.fileno() for p in self._peers.values() if p.sock is not None and not p.closed]
        if self._listener is not None and self._listen_paused_until is None:
            fds.append(self._listener.fileno())
        if self._udp is not None:
            fds.append(self._udp.fileno())
        return fds

    def close(self) -> None:
        """Close every socket of the link (idempotent)."""
        if self._closed:
            return
        self._closed = True
        for p in self._peers.values():
            if p.sock is not None:
                try:
                    p.sock.close()
                except OSError:
                    log.debug("closing peer %d failed", p.ident, exc_info=True)
            p.closed = True
        for s in (self._listener, self._udp):
            if s is not None:
                s.close()
        self._selector.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------------

    def _tap(self, direction: Direction, outcome: Outcome, raw: bytes, msg: Message | None, peer: int,
             reason: str = "") -> None:
        if msg is not None and outcome is not Outcome.BAD:
            v2 = raw[0] == 0xFD
            # seq, system, component from the frame itself (v2 header: 4, 5, 6; v1: 2, 3, 4)
            seq, src_sys, src_comp = (raw[4], raw[5], raw[6]) if v2 else (raw[2], raw[3], raw[4])
            rec = PacketRecord(
                direction=direction, outcome=outcome, wall_time_ns=time.time_ns(), raw=bytes(raw),
                name=msg.get_type(), msg_id=msg.get_msgId(), src_system=src_sys, src_component=src_comp, seq=seq,
                signed=bool(v2 and raw[2] & 1), fields=fields_of(msg), peer=peer, reason=reason)
        else:
            rec = PacketRecord(
                direction=direction, outcome=outcome, wall_time_ns=time.time_ns(), raw=bytes(raw),
                name="BAD_DATA", msg_id=-1, src_system=0, src_component=0, seq=0, signed=False, fields={},
                peer=peer, reason=reason)
        for tap in self._taps:
            tap(rec)

    def _write(self, raw: bytes, peer: int | None) -> None:
        if peer is not None:
            targets = [self._peers[peer]] if peer in self._peers else []
        else:
            targets = list(self._peers.values())
        if self.kind == "tcp" and targets and all(p.closed for p in targets):
            raise LinkClosedError(f"{self.address}: the remote end closed the connection")
        for p in targets:
            if p.closed:
                continue
            if p.sock is None:  # UDP
                try:
                    assert self._udp is not None
                    self._udp.sendto(raw, p.addr)
                    self._counts["bytes_sent"] += len(raw)
                except OSError as exc:
                    # a UDP send to a peer that went away; the next datagram may get through
                    log.debug("%s: sendto %s failed: %s", self.address, p.addr, exc)
                continue
            p.txbuf += raw
            if not self._batch:
                self._flush_peer(p)
            if len(p.txbuf) > self._tx_limit:
                # a peer that stops reading must not stall us (ArduPilot's SITL does stall): drop its backlog
                self._counts["tx_overflow_bytes"] += len(p.txbuf)
                log.warning("%s: peer %d is not reading; dropped %d bytes of output", self.address, p.ident,
                            len(p.txbuf))
                p.txbuf.clear()

    def _flush_peer(self, p: _Peer) -> None:
        if not p.txbuf or p.sock is None or p.closed:
            return
        try:
            n = p.sock.send(p.txbuf)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._drop_peer(p, f"send failed: {exc}")
            return
        self._counts["bytes_sent"] += n
        del p.txbuf[:n]

    def _drop_peer(self, p: _Peer, why: str) -> None:
        if p.closed:
            return
        log.debug("%s: peer %d gone (%s)", self.address, p.ident, why)
        p.closed = True
        self._silent.pop(p.ident, None)
        if p.sock is not None:
            try:
                self._selector.unregister(p.sock)
            except (KeyError, ValueError):
                pass  # never registered, or its descriptor is already gone
            try:
                p.sock.close()
            except OSError:
                log.debug("close of peer %d failed", p.ident, exc_info=True)
        elif self._udp_peers.get(p.addr) == p.ident:
            del self._udp_peers[p.addr]
        if self.kind != "tcp":
            # server side: forget it; a client link keeps the closed peer so send() can raise
            self._peers.pop(p.ident, None)

    def _close_client(self, p: _Peer, why: str) -> None:
        """Close (TCP) or forget (UDP) a client that came to us, counted in `clients_closed`."""
        self._counts["clients_closed"] += 1
        log.debug("%s: closing client %d %s: %s", self.address, p.ident, p.addr, why)
        self._drop_peer(p, why)

    def _make_room(self, why: str, silent_only: bool = False) -> bool:
        """Close the client that has been silent longest (no valid frame yet), else (not `silent_only`) the one
        quiet the longest. The udpout target is never chosen. False when there was nobody to close.
        """
        victim = next(iter(self._silent.values()), None)
        if victim is None and not silent_only:
            spoken = [p for p in self._peers.values()
                      if not p.closed and p.valid_s is not None and p.addr != self._udp_target]
            victim = min(spoken, key=lambda p: p.valid_s or 0.0, default=None)
        if victim is None:
            return False
        self._close_client(victim, why)
        return True

    def _expire_silent(self, now: float) -> float:
        """Close the clients that have sent no valid frame within HANDSHAKE_S; seconds until the next expires."""
        while self._silent:
            p = next(iter(self._silent.values()))
            left = p.connected_s + HANDSHAKE_S - now
            if left > 0.0:
                return left
            self._close_client(p, f"no valid MAVLink frame within {HANDSHAKE_S:g} s")
        return math.inf

    def _read(self, timeout_s: float) -> list[Received]:
        if self._closed:
            raise LinkClosedError(f"{self.address}: link is closed")
        for p in list(self._peers.values()):
            if p.txbuf:
                self._flush_peer(p)
        if self.kind == "tcp" and all(p.closed for p in self._peers.values()):
            raise LinkClosedError(f"{self.address}: the remote end closed the connection")
        now = time.monotonic()
        wait_s = min(max(0.0, timeout_s), self._expire_silent(now))
        if self._listen_paused_until is not None:
            if now >= self._listen_paused_until:
                self._listen_paused_until = None
                self._selector.register(self._listener, selectors.EVENT_READ, _LISTENER)
            else:
                wait_s = min(wait_s, self._listen_paused_until - now)
        events = self._selector.select(wait_s)  # retried by Python on EINTR
        out: list[Received] = []
        for key, _ in events:
            what = key.data
            if what is _LISTENER:
                self._accept(out)
            elif what is _UDP:
                self._read_udp(out)
            elif not what.closed:  # a peer closed earlier in this loop (to make room) is skipped
                self._read_tcp(what, out)
        if not out and self.kind == "tcp" and self._peers and all(p.closed for p in self._peers.values()):
            # the remote end closed in this read: say so now, not at the next one (a caller draining a backlog
            # stops at the first read that brings nothing)
            raise LinkClosedError(f"{self.address}: the remote end closed the connection")
        return out

    def _accept(self, out: list[Received]) -> None:
        assert self._listener is not None
        for _ in range(_ACCEPTS_PER_POLL):
            try:
                sock, addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._counts["accept_errors"] += 1
                self._log_accept_error(exc)
                if exc.errno in _ACCEPT_TRANSIENT:
                    continue
                if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM) and \
                        self._make_room("to free a file descriptor for a new client", silent_only=True):
                    continue
                # nothing to free: the pending connection would wake us at once, again and again;
                # stop watching the listener for a while (the kernel keeps the connections queued)
                self._selector.unregister(self._listener)
                self._listen_paused_until = time.monotonic() + _ACCEPT_PAUSE_S
                return
            try:
                sock.setblocking(False)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError as exc:  # reset before we could take it
                log.debug("%s: new connection from %s failed: %s", self.address, addr, exc)
                sock.close()
                continue
            if sum(1 for p in self._peers.values() if not p.closed) >= MAX_CLIENTS:
                self._make_room(f"{MAX_CLIENTS} clients already connected")
            peer = self._add_peer(sock, addr, came_to_us=True)
            # a client that speaks first is heard at once: under a flood of silent connections it is
            # then past its handshake before the newer ones can push it out
            self._read_tcp(peer, out)

    def _log_accept_error(self, exc: OSError) -> None:
        now = time.monotonic()
        if now - self._accept_logged_s < _ACCEPT_LOG_INTERVAL_S:
            self._accept_unlogged += 1
            return
        more = f" ({self._accept_unlogged} more in the last {now - self._accept_logged_s:.0f} s)" \
            if self._accept_unlogged else ""
        log.warning("%s: cannot accept a connection: %s%s", self.address, exc.strerror or exc, more)
        self._accept_logged_s = now
        self._accept_unlogged = 0

    def _read_tcp(self, p: _Peer, out: list[Received]) -> None:
        assert p.sock is not None
        try:
            data = p.sock.recv(_RECV_CHUNK)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._drop_peer(p, f"recv failed: {exc}")
            return
        if not data:
            self._drop_peer(p, "closed by the remote end")
            return
        self._parse(p, data, out)

    def _read_udp(self, out: list[Received]) -> None:
        assert self._udp is not None
        for _ in range(256):  # bounded: other work must go on under a flood
            try:
                data, addr = self._udp.recvfrom(_RECV_CHUNK)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                # e.g. ECONNREFUSED from an ICMP unreachable after a udpout send
                log.debug("%s: recvfrom failed: %s", self.address, exc)
                return
            ident = self._udp_peers.get(addr)
            if ident is None or ident not in self._peers:
                if len(self._udp_peers) >= MAX_CLIENTS:
                    # many source addresses (a flood): forget a silent one, else the one quiet the longest
                    self._make_room(f"{MAX_CLIENTS} UDP senders already known")
                peer = self._new_peer(None, addr, came_to_us=addr != self._udp_target)
                self._udp_peers[addr] = peer.ident
            else:
                peer = self._peers[ident]
            self._parse(peer, data, out)

    def _parse(self, p: _Peer, data: bytes, out: list[Received]) -> None:
        self._counts["bytes_received"] += len(data)
        parser = p.parser
        try:
            msgs = parser.parse_buffer(data) or []
        except (_dialect.MAVError, struct.error, ValueError, IndexError, TypeError) as exc:
            # robust parsing should turn bad input into BAD_DATA; anything left resets this stream
            self._counts["bad_packets"] += 1
            log.debug("%s: parser error from peer %d: %s", self.address, p.ident, exc)
            parser.buf = bytearray()
            parser.buf_index = 0
            parser.expected_length = _dialect.HEADER_LEN_V1 + 2
            msgs = []
        if parser.buf_index > _COMPACT_AT:
            # pymavlink only frees its buffer when it is empty; keep a long stream from growing it
            parser.buf = parser.buf[parser.buf_index:]
            parser.buf_index = 0
        now_s = time.monotonic() if msgs else 0.0
        for msg in msgs:
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                self._counts["bad_packets"] += 1
                if self._taps:
                    self._tap(Direction.RX, Outcome.BAD, bytes(msg.get_msgbuf()), None, p.ident,
                              str(getattr(msg, "reason", "")))
                continue
            if mtype.startswith("UNKNOWN"):
                self._counts["bad_packets"] += 1
                if self._taps:
                    self._tap(Direction.RX, Outcome.BAD, bytes(msg.get_msgbuf()), None, p.ident, "unknown message id")
                continue
            raw = bytes(msg.get_msgbuf())
            signed = False
            if self._signature is not None:
                timestamp, reason = self._signature.check(msg)
                if reason:
                    self._counts["signature_rejected"] += 1
                    p.rejected += 1
                    # the first rejection of a peer is a warning (visible by default), the rest are counted
                    (log.warning if p.rejected == 1 else log.debug)(
                        "%s: ignored a packet from peer %d %s: %s (%d so far)",
                        self.address, p.ident, p.addr, reason, p.rejected)
                    if self._taps:
                        self._tap(Direction.RX, Outcome.REJECTED, raw, msg, p.ident, reason)
                    continue
                signed = True
                self._encoder.follow_timestamp(timestamp)
            # a valid frame (the simulated loss below stands for the radio, after it was heard)
            if p.valid_s is None:
                self._silent.pop(p.ident, None)
            p.valid_s = now_s
            if self._loss > 0.0 and self._rng_rx.random() < self._loss:
                self._counts["dropped_rx"] += 1
                if self._taps:
                    self._tap(Direction.RX, Outcome.DROPPED, raw, msg, p.ident)
                continue
            self._counts["received"] += 1
            if self._taps:
                self._tap(Direction.RX, Outcome.OK, raw, msg, p.ident)
            self._last[mtype] = msg
            for cb in self._subscribers:
                cb(msg)
            out.append(Received(msg, p.ident, signed))


def open_link(address: str, **kwargs: Any) -> Link:
    """Open a link (see `Link` for the keyword options: src_system, signing_key, loss, seed, tap, ...)."""
    return Link(address, **kwargs)


def select_links(links: Sequence[Link], timeout_s: float) -> None:
    """Wait at most `timeout_s` until any of `links` has something to read."""
    fds = {fd for ln in links if not ln.closed for fd in ln.fileno_list()}
    if not fds:
        time.sleep(max(0.0, timeout_s))
        return
    with selectors.DefaultSelector() as sel:  # epoll: descriptors above 1024 are fine
        for fd in fds:
            sel.register(fd, selectors.EVENT_READ)
        sel.select(max(0.0, timeout_s))
