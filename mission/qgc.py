"""Mission files: QGroundControl `.plan` JSON, QGC WPL 110 `.waypoints` (MAVProxy's `wp load`) and avops mission JSON."""

from __future__ import annotations

import json
import logging
import math
import struct
from decimal import Decimal
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from logs.errors import InputFileError
from logs.files import atomic_write, require_regular
from mission.errors import MissionError
from mission.paths import name_problem
from mission.items import DEG_E7, MissionInputError, LOCATION_COMMANDS, Flavor, MavCmd, MavFrame, MissionItem

log = logging.getLogger(__name__)

WPL_HEADER = "QGC WPL 110"
MISSION_FORMAT = "avops-mission"
MISSION_VERSION = 1

# MAV_AUTOPILOT and MAV_TYPE numbers QGroundControl writes into a plan (MAVLink common.xml)
_FIRMWARE_ARDUPILOT = 3
_FIRMWARE_PX4 = 12
_VEHICLE_FIXED_WING = 1
# QGroundControl's AltMode (QGroundControlQmlGlobal): 0 mixed (a plan's items differ), 1 relative to home
# (MAV_FRAME_GLOBAL_RELATIVE_ALT), 2 AMSL (MAV_FRAME_GLOBAL), 4 terrain frame (MAV_FRAME_GLOBAL_TERRAIN_ALT);
# 3 is QGroundControl's own above-terrain calculation, which avops never writes
_ALT_MODE_MIXED = 0
_ALT_MODE = {MavFrame.GLOBAL_RELATIVE_ALT: 1, MavFrame.GLOBAL_RELATIVE_ALT_INT: 1, MavFrame.GLOBAL: 2, MavFrame.GLOBAL_INT: 2,
             MavFrame.GLOBAL_TERRAIN_ALT: 4, MavFrame.GLOBAL_TERRAIN_ALT_INT: 4}
# QGroundControl writes the plain frames in a plan (it picks MISSION_ITEM_INT itself when it uploads), ArduPilot
# reports them in its MISSION_ITEM_INT (so MAVProxy's `wp save` writes them), and QGroundControl reads any other
# frame of a .waypoints line as relative to home (SimpleMissionItem); MAVLink deprecates the _INT frames for the
# plain ones. avops sends the _INT frames: a plan keeps them in an `avops_frame` key, to read back exactly
_QGC_FRAME = {MavFrame.GLOBAL_INT: MavFrame.GLOBAL, MavFrame.GLOBAL_RELATIVE_ALT_INT: MavFrame.GLOBAL_RELATIVE_ALT,
               MavFrame.GLOBAL_TERRAIN_ALT_INT: MavFrame.GLOBAL_TERRAIN_ALT}
# QGroundControl's default cruise speed of a fixed-wing plan (its time estimates), when the aircraft's is not given
DEFAULT_CRUISE_SPEED_M_S = 15.0


class MissionFileError(MissionInputError):
    """Raised when a mission file (.plan, .waypoints, mission JSON) is malformed; names the file and the field."""

    exit_code = 2


def format_float32(value: float) -> str:
    """Shortest decimal text that reads back as the same float32 ('nan' for NaN)."""
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    for digits in range(1, 10):
        text = f"{value:.{digits}g}"
        try:
            back = struct.unpack("<f", struct.pack("<f", float(text)))[0]
        except OverflowError:  # rounded up past the largest float32
            continue
        if back == value:
            return _plain(text)
    return repr(value)


def _plain(text: str) -> str:
    # MAVProxy writes plain decimals ("%f"); keep that look for ordinary magnitudes, same digits
    value = Decimal(text)
    if value != 0 and not Decimal("1e-4") <= abs(value) < Decimal("1e16"):
        return text
    plain = format(value, "f")
    return plain if "." in plain else plain + ".0"


def _deg_text(value_e7: int) -> str:
    # exactly the decimal of value_e7 * 1e-7, so reading it back and rounding gives the integer
    sign = "-" if value_e7 < 0 else ""
    whole, frac = divmod(abs(value_e7), DEG_E7)
    return f"{sign}{whole}.{frac:07d}"


def _e7(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MissionFileError(f"{where}: expected degrees as a finite number, found {value!r}")
    return int(round(float(value) * DEG_E7))


# ---------------------------------------------------------------- WPL 110 ----

def write_wpl(items: Sequence[MissionItem], home: MissionItem | None = None) -> str:
    """QGC WPL 110 text: one tab-separated line per item, columns as MAVProxy writes them.

    seq, current, frame, command, param1..4, x (lat deg), y (lon deg), z, autocontinue. MAVProxy
    prints six decimals; avops prints every digit a MISSION_ITEM_INT value needs (1e-7 degree,
    shortest float32 text) so that reading the file back gives the same integers and floats.
    Line 0 of a WPL 110 file is home for QGroundControl and Mission Planner whatever the
    firmware: a mission without a home item (PX4's) is written after `home`, renumbered from 1.
    """
    lines = [WPL_HEADER]
    if home is not None:
        items = [replace(home, seq=0, current=0)] + [replace(it, seq=it.seq + 1) for it in items]
    for it in items:
        cols = [
            str(it.seq), str(it.current), str(it.frame), str(it.command),
            format_float32(it.param1), format_float32(it.param2), format_float32(it.param3), format_float32(it.param4),
            _deg_text(it.x), _deg_text(it.y), format_float32(it.z), str(it.autocontinue),
        ]
        lines.append("\t".join(cols))
    return "\n".join(lines) + "\n"


def read_wpl(text: str, source: str = "<wpl>") -> list[MissionItem]:
    """Items of a QGC WPL 110 file (as MAVProxy's `wp save`, Mission Planner or `write_wpl` write it)."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        found = lines[0].strip() if lines else "an empty file"
        raise MissionFileError(f"{source}: line 1: expected '{WPL_HEADER}', found {found!r}")
    items: list[MissionItem] = []
    for number, line in enumerate(lines[1:], start=2):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cols = stripped.split()
        if len(cols) != 12:
            raise MissionFileError(f"{source}: line {number}: expected 12 columns, found {len(cols)}")
        try:
            ints = [int(cols[i]) for i in (0, 1, 2, 3, 11)]
        except ValueError as exc:
            raise MissionFileError(f"{source}: line {number}: expected integers in columns 1-4 and 12, found {cols}") from exc
        try:
            floats = [float(c) for c in cols[4:11]]
        except ValueError as exc:
            raise MissionFileError(f"{source}: line {number}: expected numbers in columns 5-11, found {cols[4:11]}") from exc
        seq, current, frame, command, autocontinue = ints
        where = f"{source}: line {number}"
        try:
            items.append(
                MissionItem(
                    seq=seq, frame=frame, command=command, current=current, autocontinue=autocontinue,
                    param1=floats[0], param2=floats[1], param3=floats[2], param4=floats[3],
                    x=_e7(floats[4], f"{where}: column 9"), y=_e7(floats[5], f"{where}: column 10"), z=floats[6],
                )
            )
        except MissionError as exc:
            raise MissionFileError(f"{where}: {exc}") from exc
    return items


# ---------------------------------------------------------------- QGC .plan ----

def _json_float(value: float) -> float | None:
    # QGroundControl writes NaN params as null
    return None if math.isnan(value) else value


def _is_home(item: MissionItem) -> bool:
    return (
        item.seq == 0 and item.command == MavCmd.NAV_WAYPOINT and item.frame == MavFrame.GLOBAL_INT
        and item.params() == (0.0, 0.0, 0.0, 0.0) and item.current == 0 and item.autocontinue == 1
    )


def write_plan(items: Sequence[MissionItem], flavor: Flavor = Flavor.ARDUPILOT,
               cruise_speed_m_s: float = DEFAULT_CRUISE_SPEED_M_S, home: MissionItem | None = None) -> dict[str, Any]:
    """QGroundControl plan (JSON object) of a mission.

    ArduPilot missions keep home in seq 0; QGroundControl keeps it in `plannedHomePosition` and
    inserts it itself when it uploads, so item 0 goes there (it must then be the home item avops
    writes: NAV_WAYPOINT, GLOBAL_INT, zero params). A PX4 mission has no home item: its
    `plannedHomePosition` is `home` (lat, lon, AMSL altitude; required). `params` are the seven
    MAVLink params with lat/lon in degrees (exactly the 1e-7 integers) and NaN as null. Frames
    are QGroundControl's (0 AMSL, 3 relative, 10 terrain; the _INT frame avops sends in
    `avops_frame`), each located item says its `AltitudeMode` and `globalPlanAltitudeMode` is
    theirs when they agree (0, mixed, otherwise). An item with `current` set keeps it in an
    `avops_current` key; QGroundControl ignores keys it does not know.
    """
    items = list(items)
    if flavor is Flavor.ARDUPILOT:
        if not items or not _is_home(items[0]):
            raise MissionError("write_plan: an ArduPilot mission needs item 0 = home (NAV_WAYPOINT, GLOBAL_INT, zero params)")
        home, items = items[0], items[1:]
    elif home is None:
        raise MissionError("write_plan: a PX4 mission needs its home (lat, lon, AMSL altitude) for plannedHomePosition")
    if not (math.isfinite(cruise_speed_m_s) and cruise_speed_m_s > 0):
        raise MissionError(f"write_plan: cruise speed: expected > 0 m/s, found {cruise_speed_m_s!r}")
    first_seq = 1 if flavor is Flavor.ARDUPILOT else 0
    out_items = []
    for n, it in enumerate(items):
        if it.seq != first_seq + n:
            raise MissionError(f"write_plan: item {n}: expected seq {first_seq + n}, found {it.seq}")
        entry: dict[str, Any] = {
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": n + 1,
            "frame": int(_QGC_FRAME.get(it.frame, it.frame)),
            "params": [_json_float(it.param1), _json_float(it.param2), _json_float(it.param3), _json_float(it.param4),
                       it.x / DEG_E7, it.y / DEG_E7, _json_float(it.z)],
            "type": "SimpleItem",
        }
        if it.command in LOCATION_COMMANDS and it.frame in _ALT_MODE:
            entry.update(Altitude=_json_float(it.z), AltitudeMode=_ALT_MODE[MavFrame(it.frame)], AMSLAltAboveTerrain=None)
        if it.frame in _QGC_FRAME:
            entry["avops_frame"] = int(it.frame)
        if it.autocontinue not in (0, 1):
            entry["avops_autocontinue"] = it.autocontinue
        if it.current:
            entry["avops_current"] = it.current
        if it.mission_type:
            entry["avops_mission_type"] = it.mission_type
        out_items.append(entry)
    home_pos = [home.x / DEG_E7, home.y / DEG_E7, home.z]
    modes = {e["AltitudeMode"] for e in out_items if "AltitudeMode" in e}
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": cruise_speed_m_s,
            "firmwareType": _FIRMWARE_ARDUPILOT if flavor is Flavor.ARDUPILOT else _FIRMWARE_PX4,
            "globalPlanAltitudeMode": modes.pop() if len(modes) == 1 else _ALT_MODE_MIXED,
            "hoverSpeed": 5,
            "items": out_items,
            "plannedHomePosition": home_pos,
            "vehicleType": _VEHICLE_FIXED_WING,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def _num(value: Any, where: str, allow_null: bool = True) -> float:
    if value is None and allow_null:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MissionFileError(f"{where}: expected a number{' or null' if allow_null else ''}, found {value!r}")
    return float(value)


def read_plan(data: Any, source: str = "<plan>") -> tuple[list[MissionItem], Flavor]:
    """Items of a QGroundControl plan (parsed JSON) and the flavor its firmwareType says."""
    if not isinstance(data, Mapping) or data.get("fileType") != "Plan":
        raise MissionFileError(f"{source}: fileType: expected 'Plan', found {data.get('fileType') if isinstance(data, Mapping) else type(data).__name__!r}")
    mission = data.get("mission")
    if not isinstance(mission, Mapping):
        raise MissionFileError(f"{source}: mission: expected an object, found {mission!r}")
    firmware = mission.get("firmwareType", _FIRMWARE_ARDUPILOT)
    flavor = Flavor.PX4 if firmware == _FIRMWARE_PX4 else Flavor.ARDUPILOT
    raw_items = mission.get("items")
    if not isinstance(raw_items, list):
        raise MissionFileError(f"{source}: mission.items: expected a list, found {raw_items!r}")
    items: list[MissionItem] = []
    if flavor is Flavor.ARDUPILOT:
        home = mission.get("plannedHomePosition")
        if not isinstance(home, list) or len(home) != 3:
            raise MissionFileError(f"{source}: mission.plannedHomePosition: expected [lat, lon, alt], found {home!r}")
        where = f"{source}: mission.plannedHomePosition"
        items.append(MissionItem(seq=0, frame=MavFrame.GLOBAL_INT, command=MavCmd.NAV_WAYPOINT,
                                 x=_e7(home[0], f"{where}[0]"), y=_e7(home[1], f"{where}[1]"), z=_num(home[2], f"{where}[2]", False)))
    seq = len(items)
    for n, raw in enumerate(raw_items):
        where = f"{source}: mission.items[{n}]"
        if not isinstance(raw, Mapping):
            raise MissionFileError(f"{where}: expected an object, found {raw!r}")
        if raw.get("type") != "SimpleItem":
            raise MissionFileError(f"{where}.type: expected 'SimpleItem' (complex items such as surveys are not supported), found {raw.get('type')!r}")
        params = raw.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{where}.params: expected a list of 7, found {params!r}")
        for key in ("command", "frame") + (("avops_frame",) if "avops_frame" in raw else ()):
            if isinstance(raw.get(key), bool) or not isinstance(raw.get(key), int):
                raise MissionFileError(f"{where}.{key}: expected an integer, found {raw.get(key)!r}")
        autocontinue = raw.get("avops_autocontinue", int(bool(raw.get("autoContinue", True))))
        frame = raw.get("avops_frame", raw["frame"])
        try:
            items.append(
                MissionItem(
                    seq=seq, frame=frame, command=raw["command"],
                    current=raw.get("avops_current", 0), autocontinue=autocontinue,
                    param1=_num(params[0], f"{where}.params[0]"), param2=_num(params[1], f"{where}.params[1]"),
                    param3=_num(params[2], f"{where}.params[2]"), param4=_num(params[3], f"{where}.params[3]"),
                    x=_e7(0.0 if params[4] is None else params[4], f"{where}.params[4]"),
                    y=_e7(0.0 if params[5] is None else params[5], f"{where}.params[5]"),
                    z=_num(params[6], f"{where}.params[6]"),
                    mission_type=raw.get("avops_mission_type", 0),
                )
            )
        except MissionFileError:
            raise
        except MissionError as exc:
            raise MissionFileError(f"{where}: {exc}") from exc
        seq += 1
    return items, flavor


# ---------------------------------------------------------------- avops mission JSON ----

def write_mission_json(missions: Mapping[str, Sequence[MissionItem]], flavor: Flavor = Flavor.ARDUPILOT) -> dict[str, Any]:
    """avops mission JSON: {format, version, flavor, vehicles: {name: [item, ...]}} (NaN params as null)."""
    return {
        "format": MISSION_FORMAT,
        "version": MISSION_VERSION,
        "flavor": flavor.value,
        "vehicles": {name: [it.to_dict() for it in items] for name, items in missions.items()},
    }


def read_mission_json(data: Any, source: str = "<mission>") -> tuple[dict[str, list[MissionItem]], Flavor]:
    """Missions of an avops mission JSON (parsed) and their flavor."""
    if not isinstance(data, Mapping) or data.get("format") != MISSION_FORMAT:
        found = data.get("format") if isinstance(data, Mapping) else type(data).__name__
        raise MissionFileError(f"{source}: format: expected {MISSION_FORMAT!r}, found {found!r}")
    if data.get("version") != MISSION_VERSION:
        raise MissionFileError(f"{source}: version: expected {MISSION_VERSION}, found {data.get('version')!r}")
    try:
        flavor = Flavor(data.get("flavor", "ardupilot"))
    except ValueError as exc:
        raise MissionFileError(f"{source}: flavor: expected 'ardupilot' or 'px4', found {data.get('flavor')!r}") from exc
    vehicles = data.get("vehicles")
    if not isinstance(vehicles, Mapping):
        raise MissionFileError(f"{source}: vehicles: expected an object, found {vehicles!r}")
    out: dict[str, list[MissionItem]] = {}
    for name, raw_items in vehicles.items():
        if not isinstance(raw_items, list):
            raise MissionFileError(f"{source}: vehicles.{name}: expected a list, found {raw_items!r}")
        items = []
        for n, raw in enumerate(raw_items):
            try:
                items.append(MissionItem.from_dict(raw, f"vehicles.{name}[{n}]"))
            except MissionError as exc:
                raise MissionFileError(f"{source}: {exc}") from exc
        problem = name_problem(name)
        if problem is not None:
            raise MissionFileError(f"{source}: vehicles: {problem}")
        out[str(name)] = items
    return out, flavor


def is_mission_json(data: Any) -> bool:
    """True when parsed JSON is an avops mission file (not a plan)."""
    return isinstance(data, Mapping) and data.get("format") == MISSION_FORMAT


# ---------------------------------------------------------------- checks ----

def check_sequence(items: Sequence[MissionItem], flavor: Flavor, source: str) -> None:
    """Refuse (MissionFileError, exit 2, every problem at once) a mission an autopilot cannot fly as written: no
    item (after home, for ArduPilot), a seq that is not the item's position (a gap or a repeat), or a frame
    that is not a MAV_FRAME of mission items (mission.items.MavFrame)."""
    problems = []
    first = 1 if flavor is Flavor.ARDUPILOT else 0
    if len(items) <= first:
        problems.append(f"expected at least one mission item{' after home (item 0)' if first else ''}, found none")
    frames = ", ".join(f"{f.value} ({f.name})" for f in MavFrame)
    for k, it in enumerate(items):
        if it.seq != k:
            problems.append(f"item {k}: seq: expected {k} (items numbered 0, 1, 2, ... without gaps), found {it.seq}")
        if it.frame not in MavFrame._value2member_map_:
            problems.append(f"item {k}: frame: expected one of {frames}, found {it.frame}")
    if problems:
        raise MissionFileError("\n".join(f"{source}: {p}" for p in problems[:20])
                               + (f"\n{source}: ... and {len(problems) - 20} more" if len(problems) > 20 else ""))


# ---------------------------------------------------------------- files ----

def _qgc_frame(item: MissionItem) -> MissionItem:
    return replace(item, frame=int(_QGC_FRAME.get(item.frame, item.frame)))


def save(path: Path, items: Sequence[MissionItem], flavor: Flavor = Flavor.ARDUPILOT, *,
         home: MissionItem | None = None, cruise_speed_m_s: float = DEFAULT_CRUISE_SPEED_M_S) -> None:
    """Write `items` to `path`: `.plan` as QGroundControl JSON, `.waypoints`/`.txt` as WPL 110.

    A PX4 mission (no home item) needs `home`: the plan's `plannedHomePosition`, the WPL file's line 0. The WPL
    file has QGroundControl's frames (0 AMSL, 3 relative, 10 terrain) for the _INT frames avops sends: the same
    altitudes, read by QGroundControl and Mission Planner as what they are."""
    path = Path(path)
    if path.suffix == ".plan":
        atomic_write(path, json.dumps(write_plan(items, flavor, cruise_speed_m_s, home), indent=4, allow_nan=False) + "\n")
    elif path.suffix in (".waypoints", ".txt", ".wpl"):
        if flavor is Flavor.PX4 and home is None:
            raise MissionError(f"{path}: a PX4 mission needs its home for line 0 of a WPL 110 file")
        items, home = [_qgc_frame(it) for it in items], None if flavor is Flavor.ARDUPILOT else _qgc_frame(home)
        atomic_write(path, write_wpl(items, home))
    else:
        raise MissionFileError(f"{path}: expected a .plan or .waypoints file name, found suffix {path.suffix!r}")


def read_text(path: Path, expected: str) -> str:
    """The UTF-8 text of the file at `path`; MissionFileError (exit 2) naming the file and saying what it is instead
    (unreadable, binary, UTF-16, another 8-bit encoding such as Latin-1)."""
    try:
        raw = require_regular(path).read_bytes()  # a FIFO would block the read, a device never end it
    except InputFileError as exc:
        raise MissionFileError(str(exc)) from None
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise MissionFileError(f"{path}: expected {expected} in UTF-8, found UTF-16 text (a byte-order mark); save it as UTF-8")
    if b"\x00" in raw:
        raise MissionFileError(f"{path}: expected {expected} in UTF-8, found binary data (a NUL byte at offset {raw.index(0)})")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MissionFileError(f"{path}: expected {expected} in UTF-8, found a byte that is not UTF-8 at offset {exc.start} "
                               f"(0x{raw[exc.start]:02x}: another encoding such as Latin-1?)") from None


def parse_json(text: str, source: str, expected: str) -> Any:
    """Parsed JSON text; MissionFileError (exit 2) naming `source` for invalid JSON, nesting too deep for the parser
    and integers too long to convert (Python's 4300-digit limit)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{source}: expected {expected}, found invalid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    except RecursionError:
        raise MissionFileError(f"{source}: expected {expected}, found JSON nested too deeply to read") from None
    except ValueError as exc:  # an integer of more than sys.get_int_max_str_digits() digits
        raise MissionFileError(f"{source}: expected {expected}, found a number that cannot be read: {exc}") from None


def read_json(path: Path, expected: str) -> Any:
    """The parsed JSON of the file at `path` (read_text, then parse_json)."""
    return parse_json(read_text(path, expected), str(path), expected)


def load(path: Path) -> tuple[list[MissionItem], Flavor]:
    """Read a `.plan` (QGroundControl) or WPL 110 file; the kind is told by content, not name."""
    path = Path(path)
    expected = "a QGC WPL 110 or QGroundControl .plan file"
    text = read_text(path, expected)
    if text.lstrip().startswith("QGC WPL"):
        items, flavor = read_wpl(text, str(path)), Flavor.ARDUPILOT
    else:
        items, flavor = read_plan(parse_json(text, str(path), expected), str(path))
    check_sequence(items, flavor, str(path))
    return items, flavor
