"""Records an avops run into one MCAP file: JSON channels with schemas, zstd chunks closed often (the only mcap writer)."""

from __future__ import annotations

import binascii
import math
import numbers
import os
import threading
import time
from collections.abc import Mapping
from enum import Enum
from pathlib import Path
from typing import Any, Protocol

import orjson

from logs import topics
from logs.errors import RecordError
from logs.mcap_writer import LIBRARY_IDENTIFIER
from logs.writer_thread import MAX_QUEUED, WriterThread
from planner.plan import FleetPlan
from planner.problem import Problem

NS_PER_S = 1_000_000_000
# The issue allows losing at most the last second of a killed run; closing chunks twice as often
# leaves room for a flush that is late because the machine is busy.
DEFAULT_FLUSH_INTERVAL_S = 0.5
_ZERO_COVARIANCE = (0,) * 9  # "unknown" covariance; integers are JSON numbers too, and shorter
_JSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY
_FIX, _STATE, _MAVLINK = topics.VehicleTopic.FIX, topics.VehicleTopic.STATE, topics.VehicleTopic.MAVLINK
# module-level names for the per-message path (a global lookup is cheaper than an attribute chain)
_dumps = orjson.dumps
_b64 = binascii.b2a_base64
_wall_ns = time.time_ns
# a dict rather than Direction(value): enum lookups cost more than the rest of a MAVLink record
_DIRECTIONS: dict[object, str] = {d.value: d.value for d in topics.Direction}


class LiveSink(Protocol):
    """Something that receives every recorded message as well (logs.live.LiveServer)."""

    def publish(self, topic: str, schema_name: str, data: bytes, log_time_ns: int) -> None:
        """Send one JSON-encoded message of `topic` stamped `log_time_ns`."""


def _json_default(value: Any) -> Any:
    # bytes become lists of integers so that decoded MAVLink fields stay plain JSON
    if isinstance(value, (bytes, bytearray, memoryview)):
        return list(bytes(value))
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, (set, frozenset, tuple)):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def encode_json(value: Any, what: str) -> bytes:
    """JSON bytes of `value` (NaN and infinities become null, bytes lists of integers)."""
    try:
        return orjson.dumps(value, default=_json_default, option=_JSON_OPTIONS)
    except TypeError as exc:
        raise RecordError(f"{what}: expected JSON-serialisable data, found {exc}") from exc


def _check_time(time_s: float, what: str) -> None:
    if not isinstance(time_s, numbers.Real) or isinstance(time_s, bool) or not math.isfinite(time_s):
        raise RecordError(f"{what}: time_s: expected a finite number of seconds, found {time_s!r}")


def _validator(schema_name: str) -> Any:
    # jsonschema is only needed for the rare, structured messages (plans, tables, task events)
    import jsonschema

    schema = topics.schema(schema_name)
    return jsonschema.Draft202012Validator(schema)


def _validate(validator: Any, value: Any, what: str) -> None:
    error = next(iter(validator.iter_errors(value)), None)
    if error is not None:
        path = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in error.absolute_path)
        raise RecordError(f"{what}: {path.lstrip('.') or '(message)'}: {error.message}")


class Recorder:
    """Writes one run into an MCAP file; thread-safe, so several vehicle links may feed it.

    Every message is JSON with a JSON Schema. Its log time is the run's wall-clock start plus
    the mission time `time_s` (nanoseconds since the Unix epoch, so Foxglove shows the real date
    and the mission's own pace); its publish time is the wall clock when it was recorded.
    Chunks are closed at least every `flush_interval_s` of wall time and at every plan, so a
    killed run loses at most that much. Use as a context manager; `close()` writes the summary.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        start_unix_s: float,
        metadata: Mapping[str, Any] | None = None,
        *,
        live: LiveSink | None = None,
        flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
        chunk_size_bytes: int = 1024 * 1024,
    ) -> None:
        if not math.isfinite(start_unix_s) or start_unix_s < 0:
            raise RecordError(f"{path}: start_unix_s: expected seconds since the Unix epoch >= 0, found {start_unix_s!r}")
        if not flush_interval_s > 0:
            raise RecordError(f"{path}: flush_interval_s: expected > 0, found {flush_interval_s!r}")
        self.path = Path(path)
        self.start_unix_ns = int(round(start_unix_s * NS_PER_S))
        self._live = live
        self._lock = threading.Lock()  # the plan revision and the table names
        # vehicle -> (topic, channel id, schema name), per vehicle channel kind, filled at a vehicle's first message:
        # building the topic each time costs as much as JSON (three dicts, not one keyed by the enum: hashing an
        # Enum member runs Python code)
        self._fix_entries: dict[str, tuple[str, int, str]] = {}
        self._state_entries: dict[str, tuple[str, int, str]] = {}
        self._mavlink_entries: dict[str, tuple[str, int, str]] = {}
        self._vehicle_entries = {_FIX: self._fix_entries, _STATE: self._state_entries, _MAVLINK: self._mavlink_entries}
        self._plan_revision = -1
        self._tables = 0
        self._table_names: set[str] = set()
        self._validators: dict[str, Any] = {}
        run = {topics.START_UNIX_NS_KEY: str(self.start_unix_ns), topics.FORMAT_VERSION_KEY: topics.FORMAT_VERSION}
        run.update({str(k): str(v) for k, v in (metadata or {}).items()})
        self._writer = WriterThread(self.path, chunk_size_bytes, flush_interval_s,
                                    f"{topics.LIBRARY_PREFIX} logs format {topics.FORMAT_VERSION}; {LIBRARY_IDENTIFIER}", run)
        # the writer's own queue and registry, read on the hot path without a further attribute lookup
        self._queue = self._writer.queue
        self._channels = self._writer.channels
        self._schema_of_topic = self._writer.schema_of_topic

    # -- lifecycle ---------------------------------------------------------------------------

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """True once close() has been called."""
        return self._writer.closed

    def close(self) -> None:
        """Write what is queued, close the last chunk and write the summary (indexes, statistics); idempotent."""
        self._writer.close()

    def flush(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, close the chunk in progress and hand the bytes to the operating system."""
        self._writer.flush(timeout_s)

    def message_counts(self) -> dict[str, int]:
        """Messages recorded so far, per topic (waits until the queued ones are written)."""
        return self._writer.message_counts()

    # -- low level ---------------------------------------------------------------------------

    def _vehicle_entry(self, vehicle: str, kind: topics.VehicleTopic) -> tuple[str, int, str]:
        if not isinstance(vehicle, str) or not topics.is_valid_vehicle_name(vehicle):
            raise RecordError(f"vehicle: expected a name without '/' or spaces, found {vehicle!r}")
        topic = topics.vehicle_topic(vehicle, kind)
        channel_id = self._channels.get(topic) or self._writer.register(topic)
        entry = self._vehicle_entries[kind][vehicle] = (topic, channel_id, self._schema_of_topic[topic])
        return entry

    def _emit(self, topic: str, log_time_ns: int, data: bytes) -> None:
        writer = self._writer
        if not writer.accepting:
            writer.check_open()
        channel_id = self._channels.get(topic)
        if channel_id is None:
            channel_id = writer.register(topic)
        # deque.append is atomic: producers on any thread never wait for the writer
        queue = self._queue
        queue.append((channel_id, log_time_ns, data, _wall_ns()))
        if len(queue) > MAX_QUEUED:
            writer.drain_here()
        if self._live is not None:
            self._live.publish(topic, self._schema_of_topic[topic], data, log_time_ns)

    def _log_time_ns(self, time_s: float, what: str) -> int:
        # round() refuses NaN, infinities and non-numbers: the check costs nothing on good input
        try:
            log_time_ns = self.start_unix_ns + int(round(time_s * 1e9))  # 1e9, not NS_PER_S: "x" * int is a string
        except (TypeError, ValueError, OverflowError):
            _check_time(time_s, what)
            raise
        if log_time_ns < 0:
            raise RecordError(f"{what}: time_s: expected a time after the Unix epoch, found {time_s!r}")
        return log_time_ns

    def _structured(self, topic: str, time_s: float, message: dict[str, Any], what: str) -> None:
        schema_name = topics.schema_name_for(topic)
        validator = self._validators.get(schema_name)
        if validator is None:
            validator = self._validators[schema_name] = _validator(schema_name)
        data = encode_json(message, what)
        # validated as written (NaN became null), so the file holds only schema-valid messages
        _validate(validator, orjson.loads(data), what)
        self._emit(topic, self._log_time_ns(time_s, what), data)

    # -- channels ----------------------------------------------------------------------------

    def _queue_vehicle(self, entry: tuple[str, int, str], log_time_ns: int, message: dict[str, Any]) -> None:
        """The hot path of fix/state/mavlink: encode `message` and queue it on the channel `entry` names
        (topic, channel id, schema), with _emit's checks but no lookups."""
        try:
            data = _dumps(message, default=_json_default, option=_JSON_OPTIONS)
        except TypeError:
            data = encode_json(message, entry[0])  # raises the error that names the channel
        writer = self._writer
        if not writer.accepting:
            writer.check_open()
        queue = self._queue
        queue.append((entry[1], log_time_ns, data, _wall_ns()))
        if len(queue) > MAX_QUEUED:
            writer.drain_here()
        if self._live is not None:
            self._live.publish(entry[0], entry[2], data, log_time_ns)

    def fix(
        self,
        vehicle: str,
        time_s: float,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        *,
        heading_rad: float | None = None,
    ) -> None:
        """Record a position on /vehicles/<vehicle>/fix (foxglove.LocationFix: shows on the map).

        `alt_m` is the altitude the vehicle reports (metres); `heading_rad` is clockwise from north.
        """
        entry = self._fix_entries.get(vehicle) or self._vehicle_entry(vehicle, _FIX)
        topic = entry[0]
        log_time_ns = self._log_time_ns(time_s, topic)
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m)):
            for name, value in (("lat_deg", lat_deg), ("lon_deg", lon_deg), ("alt_m", alt_m)):
                if not math.isfinite(value):
                    raise RecordError(f"{topic}: {name}: expected a finite number, found {value!r}")
        message = {
            "timestamp": {"sec": log_time_ns // NS_PER_S, "nsec": log_time_ns % NS_PER_S},
            "frame_id": vehicle,
            "latitude": lat_deg,
            "longitude": lon_deg,
            "altitude": alt_m,
            "position_covariance": _ZERO_COVARIANCE,
            "position_covariance_type": 0,
            "time_s": time_s,
        }
        if heading_rad is not None:
            message["heading"] = heading_rad
        self._queue_vehicle(entry, log_time_ns, message)

    def state(self, vehicle: str, time_s: float, state: Mapping[str, Any]) -> None:
        """Record a vehicle state on /vehicles/<vehicle>/state (avops.VehicleState).

        `state` holds flat values with units in their names (roll_rad, airspeed_m_s, mode,
        armed, mission_item, fuel_fraction, ...); `time_s` is added by the recorder.
        """
        entry = self._state_entries.get(vehicle) or self._vehicle_entry(vehicle, _STATE)
        topic = entry[0]
        log_time_ns = self._log_time_ns(time_s, topic)
        if "time_s" in state:
            raise RecordError(f"{topic}: state.time_s: expected no time_s key (time_s is its own argument), found one")
        message = {"time_s": time_s}
        message.update(state)
        self._queue_vehicle(entry, log_time_ns, message)

    def mavlink(
        self,
        vehicle: str,
        time_s: float,
        direction: topics.Direction | str,
        raw: bytes,
        name: str,
        fields: Mapping[str, Any],
    ) -> None:
        """Record one MAVLink message on /vehicles/<vehicle>/mavlink: raw bytes (base64) plus name and fields."""
        entry = self._mavlink_entries.get(vehicle) or self._vehicle_entry(vehicle, _MAVLINK)
        topic = entry[0]
        log_time_ns = self._log_time_ns(time_s, topic)
        direction_name = _DIRECTIONS.get(direction) if direction.__class__ is str else _DIRECTIONS.get(getattr(direction, "value", None))
        if direction_name is None:
            raise RecordError(f"{topic}: direction: expected 'rx' or 'tx', found {direction!r}")
        message = {
            "time_s": time_s,
            "direction": direction_name,
            "name": name,
            "fields": fields,
            "raw": _b64(raw, newline=False).decode("ascii"),
        }
        self._queue_vehicle(entry, log_time_ns, message)

    def plan(self, plan: FleetPlan, time_s: float, reason: str) -> int:
        """Publish a fleet plan on /plan (its JSON, clock and names), attach its plan JSON, and close the chunk.
        Returns the plan's revision: 0, then +1 per replan."""
        _check_time(time_s, topics.PLAN)
        with self._lock:
            self._writer.check_open()
            revision = self._plan_revision + 1
        message = {
            "time_s": time_s,
            "revision": revision,
            "reason": reason,
            "clock_s": plan.clock_s,
            "vehicle_names": list(plan.vehicle_names),
            "target_names": list(plan.target_names),
            "plan": plan.to_dict(),
        }
        self._structured(topics.PLAN, time_s, message, topics.PLAN)
        self._plan_revision = revision
        name = "plan.json" if revision == 0 else f"plan-r{revision}.json"
        self.attach(name, encode_json(message["plan"], name), "application/json", time_s=time_s)
        # what people read: 214.0305, not the sum's 214.03050000000002 (the plan attachment keeps every digit)
        self.log(topics.LogLevel.INFO, f"plan r{revision} ({reason}): status {plan.plan.status.value}, makespan "
                 f"{plan.plan.makespan:.7g} s", time_s)
        self.flush()  # a plan change closes the chunk: the plan must survive a crash right after it
        return revision

    def table(self, table: Problem, time_s: float = 0.0) -> None:
        """Publish a flight-time table (its JSON form, FORMULATION.md) on /table and attach it."""
        _check_time(time_s, topics.TABLE)
        data = table.to_table()
        self._structured(topics.TABLE, time_s, {"time_s": time_s, "table": data}, topics.TABLE)
        with self._lock:
            self._tables += 1
            # named for the plan it is for, as the plans are: table.json for plan.json, table-r1.json for plan-r1.json
            revision = self._plan_revision + 1
            name = "table.json" if revision == 0 else f"table-r{revision}.json"
            if name in self._table_names:  # a second table for the same plan
                name = name.removesuffix(".json") + f"-{self._tables}.json"
            self._table_names.add(name)
        self.attach(name, encode_json(data, name), "application/json", time_s=time_s)

    def task(self, event: topics.TaskEvent) -> None:
        """Publish a task event on /tasks (avops.TaskEvent, its JSON form validated against the schema)."""
        _check_time(event.time_s, topics.TASKS)
        self._structured(topics.TASKS, event.time_s, event.to_json(), topics.TASKS)

    def routes(self, geojson: Mapping[str, Any] | str, time_s: float = 0.0) -> None:
        """Publish planned tracks as foxglove.GeoJSON on /routes (see topics.routes_geojson)."""
        _check_time(time_s, topics.ROUTES)
        text = geojson if isinstance(geojson, str) else encode_json(geojson, topics.ROUTES).decode("utf-8")
        self._structured(topics.ROUTES, time_s, {"geojson": text, "time_s": time_s}, topics.ROUTES)

    def log(self, level: topics.LogLevel | int | str, message: str, time_s: float, *, name: str = "avops") -> None:
        """Publish a line on /log (foxglove.Log): warnings, replans, holds."""
        _check_time(time_s, topics.LOG)
        if isinstance(level, str):
            try:
                level = topics.LogLevel[level.upper()]
            except KeyError:
                raise RecordError(f"{topics.LOG}: level: expected one of {[x.name.lower() for x in topics.LogLevel]}, found {level!r}") from None
        level = topics.LogLevel(int(level))
        log_time_ns = self._log_time_ns(time_s, topics.LOG)
        data = {
            "timestamp": {"sec": log_time_ns // NS_PER_S, "nsec": log_time_ns % NS_PER_S},
            "level": int(level),
            "message": str(message),
            "name": name,
            "file": "",
            "line": 0,
            "time_s": time_s,
        }
        self._emit(topics.LOG, log_time_ns, encode_json(data, topics.LOG))

    def attach(self, name: str, data: bytes | str, media_type: str = "application/octet-stream", *, time_s: float = 0.0) -> None:
        """Add an attachment (scenario TOML, table JSON, plan JSON, ...) stamped at mission time `time_s`."""
        _check_time(time_s, f"attachment {name}")
        payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
        log_time_ns = self._log_time_ns(time_s, f"attachment {name}")
        self._writer.enqueue_op("add_attachment", time.time_ns(), log_time_ns, name, media_type, payload)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Add a metadata record `name` (values are written as strings)."""
        self._writer.enqueue_op("add_metadata", name, {str(k): str(v) for k, v in data.items()})
