"""Records an avops run into one MCAP file: JSON channels with schemas, zstd chunks closed often (the only mcap writer)."""

from __future__ import annotations

import binascii
import contextlib
import logging
import math
import numbers
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Iterator, Mapping
from enum import Enum
from pathlib import Path
from typing import Any, Protocol

import orjson

from logs import topics
from logs.errors import RecordError, RecorderClosedError
from logs.files import open_locked
from logs.mcap_writer import LIBRARY_IDENTIFIER, McapWriter
from planner.plan import FleetPlan

logger = logging.getLogger(__name__)

NS_PER_S = 1_000_000_000
# The issue allows losing at most the last second of a killed run; closing chunks twice as often
# leaves room for a flush that is late because the machine is busy.
DEFAULT_FLUSH_INTERVAL_S = 0.5
_DRAIN_INTERVAL_S = 0.05  # how often the writer thread takes the queued messages
_MAX_QUEUED = 256  # queued messages before a producer writes them itself (Ctrl-C held back): few, so their bytes are still in cache
_FLUSH = "flush"  # queue marker: close the chunk, then release the waiter
_ZERO_COVARIANCE = (0,) * 9  # "unknown" covariance; integers are JSON numbers too, and shorter
_JSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY
_FIX, _STATE, _MAVLINK = topics.VehicleTopic.FIX, topics.VehicleTopic.STATE, topics.VehicleTopic.MAVLINK
# module-level names for the per-message path (a global lookup is cheaper than an attribute chain)
_dumps = orjson.dumps
_b64 = binascii.b2a_base64
_wall_ns = time.time_ns
# a dict rather than Direction(value): enum lookups cost more than the rest of a MAVLink record
_DIRECTIONS: dict[object, str] = {d.value: d.value for d in topics.Direction}


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[None]:
    """On the main thread, hold a Ctrl-C back until the block is done, then deliver it.

    Python raises KeyboardInterrupt between any two bytecodes of the main thread; inside the mcap
    writer that can drop a whole chunk (its bytes are taken from the builder before being written).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):  # SIG_IGN or SIG_DFL: nothing of Python's to hold back
        yield
        return
    caught: list[Any] = []
    signal.signal(signal.SIGINT, lambda signum, frame: caught.append(frame))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            previous(signal.SIGINT, caught[-1])  # Python's default handler raises KeyboardInterrupt now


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
        self._flush_interval_s = flush_interval_s
        self._lock = threading.Lock()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._schema_of_topic: dict[str, str] = {}
        self._counts_by_id: list[int] = [0]
        self._flush_requested = False
        self._urgent = False  # a flush is waited for: the writer thread must not skip its turn
        self._last_drain_s = 0.0
        self._callbacks: list[Any] = []
        # vehicle -> topic, per vehicle channel kind: building the name each time costs as much as JSON
        # (three dicts, not one keyed by the enum: hashing an Enum member runs Python code)
        # vehicle -> (topic, channel id, schema name), per kind, filled at a vehicle's first message
        self._fix_entries: dict[str, tuple[str, int, str]] = {}
        self._state_entries: dict[str, tuple[str, int, str]] = {}
        self._mavlink_entries: dict[str, tuple[str, int, str]] = {}
        self._vehicle_entries = {_FIX: self._fix_entries, _STATE: self._state_entries, _MAVLINK: self._mavlink_entries}
        self._pending = False
        self._error: BaseException | None = None
        self._plan_revision = -1
        self._tables = 0
        self._table_names: set[str] = set()
        self._validators: dict[str, Any] = {}
        try:
            self._file = open_locked(self.path)  # a second writer of the same file is refused (OutputError, exit 2)
        except OSError as exc:
            raise RecordError(f"{self.path}: cannot create the log: {exc.strerror or exc}") from exc
        try:
            self._writer: McapWriter | None = McapWriter(self._file, chunk_size_bytes)
            self._writer.start(profile="", library=f"{topics.LIBRARY_PREFIX} logs format {topics.FORMAT_VERSION}; {LIBRARY_IDENTIFIER}")
            run = {topics.START_UNIX_NS_KEY: str(self.start_unix_ns), topics.FORMAT_VERSION_KEY: topics.FORMAT_VERSION}
            run.update({str(k): str(v) for k, v in (metadata or {}).items()})
            self._writer.add_metadata(topics.RUN_METADATA, run)
            self._writer.flush()  # a run killed at once still leaves a file that says what it is
        except BaseException:
            self._file.close()
            raise
        self._queue: deque[tuple[Any, ...]] = deque()
        self._wake = threading.Event()
        self._stopping = False
        self._closed = False
        self._thread = threading.Thread(target=self._write_loop, name=f"mcap-writer:{self.path.name}", daemon=True)
        self._thread.start()

    # -- lifecycle ---------------------------------------------------------------------------

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """True once close() has been called."""
        return self._closed

    def close(self) -> None:
        """Write what is queued, close the last chunk and write the summary (indexes, statistics); idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stopping = True
        self._wake.set()
        while self._thread.is_alive():
            self._thread.join(0.1)
        with _sigint_deferred(), self._lock:
            writer, self._writer = self._writer, None
            if writer is not None:  # the writer thread died on an error: finish here, raising what fails
                try:
                    self._drain(writer)
                    writer.finish()
                finally:
                    self._file.close()
        if self._error is not None:
            raise RecorderClosedError(f"{self.path}: writing failed: {self._error}") from self._error
        logger.debug("closed %s: %d messages", self.path, sum(self._counts_by_id))

    def flush(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, close the chunk in progress and hand the bytes to the operating system."""
        self._check_open()
        done = threading.Event()
        self._queue.append((None, _FLUSH, done))
        self._urgent = True
        self._wake.set()
        if not done.wait(timeout_s):
            self._check_open()
            raise RecorderClosedError(f"{self.path}: the writer did not flush within {timeout_s} s")

    def message_counts(self) -> dict[str, int]:
        """Messages recorded so far, per topic (waits until the queued ones are written)."""
        if not self._closed and self._error is None:
            self.flush()
        with self._lock:
            return {topic: self._counts_by_id[cid] for topic, cid in self._channels.items()}

    def _write_loop(self) -> None:
        # Writes what producers leave queued and closes chunks on a timer, so a quiet run reaches the
        # disk too. Producers that write the queue themselves do it with Ctrl-C held back on the
        # main thread (_sigint_deferred): a KeyboardInterrupt never cuts a record or drops a chunk.
        last_flush = time.monotonic()
        while True:
            self._wake.wait(_DRAIN_INTERVAL_S)
            self._wake.clear()
            stopping = self._stopping
            now = time.monotonic()
            if (not stopping and not self._urgent and now - self._last_drain_s < _DRAIN_INTERVAL_S
                    and now - last_flush < self._flush_interval_s):
                continue  # producers are writing the queue themselves: do not fight them for the GIL
            self._urgent = False
            try:
                with self._lock:
                    writer = self._writer
                    if writer is None:
                        return
                    wrote = self._drain(writer)
                    now = time.monotonic()
                    if stopping:
                        self._writer = None
                        try:
                            writer.finish()
                        finally:
                            self._file.close()
                            self._run_callbacks()
                        return
                    if self._flush_requested or self._pending and now - last_flush >= self._flush_interval_s:
                        self._flush_requested = False
                        writer.flush()
                        self._pending = False
                        last_flush = now
                        self._run_callbacks()
            except BaseException as exc:  # kept and raised to the next caller and by close(), never dropped
                logger.exception("writing %s failed", self.path)
                self._error = exc
                return

    def _drain(self, writer: McapWriter) -> bool:
        """Write every queued item (under self._lock); True when any was written."""
        queue, counts = self._queue, self._counts_by_id
        wrote = False
        while queue:
            if writer.add_queued(queue, counts):
                wrote = True
                continue
            item = queue.popleft()
            if item[1] is _FLUSH:  # a flush waiter, released once the chunk is closed
                self._callbacks.append(item[2].set)
                self._flush_requested = True
            else:
                getattr(writer, item[1])(*item[2])
                self._pending = True
        if wrote:
            self._pending = True
        self._last_drain_s = time.monotonic()
        return wrote

    def _run_callbacks(self) -> None:
        callbacks, self._callbacks = self._callbacks, []
        for callback in callbacks:
            callback()

    def _check_open(self) -> None:
        if self._error is not None:
            raise RecorderClosedError(f"{self.path}: writing failed earlier: {self._error}") from self._error
        if self._closed:
            raise RecorderClosedError(f"{self.path}: the recorder is closed")

    # -- low level ---------------------------------------------------------------------------

    def _register(self, topic: str) -> int:
        # registering may close a full chunk: hold Ctrl-C back like any write on the main thread
        with _sigint_deferred(), self._lock:
            channel_id = self._channels.get(topic)
            if channel_id is not None:
                return channel_id
            self._check_open()
            writer = self._writer
            assert writer is not None
            schema_name = topics.schema_name_for(topic)
            schema_id = self._schemas.get(schema_name)
            if schema_id is None:
                schema_id = writer.register_schema(schema_name, topics.SCHEMA_ENCODING, topics.schema_bytes(schema_name))
                self._schemas[schema_name] = schema_id
            channel_id = writer.register_channel(topic, topics.MESSAGE_ENCODING, schema_id)
            self._schema_of_topic[topic] = schema_name
            while len(self._counts_by_id) <= channel_id:
                self._counts_by_id.append(0)
            self._channels[topic] = channel_id  # last: other threads read it without the lock
            return channel_id

    def _vehicle_entry(self, vehicle: str, kind: topics.VehicleTopic) -> tuple[str, int, str]:
        if not isinstance(vehicle, str) or not topics.is_valid_vehicle_name(vehicle):
            raise RecordError(f"vehicle: expected a name without '/' or spaces, found {vehicle!r}")
        topic = topics.vehicle_topic(vehicle, kind)
        channel_id = self._channels.get(topic) or self._register(topic)
        entry = self._vehicle_entries[kind][vehicle] = (topic, channel_id, self._schema_of_topic[topic])
        return entry

    def _emit(self, topic: str, log_time_ns: int, data: bytes) -> None:
        if self._closed or self._error is not None:
            self._check_open()
        channel_id = self._channels.get(topic)
        if channel_id is None:
            channel_id = self._register(topic)
        # deque.append is atomic: producers on any thread never wait for the writer
        queue = self._queue
        queue.append((channel_id, log_time_ns, data, _wall_ns()))
        if len(queue) > _MAX_QUEUED:
            self._drain_here()
        if self._live is not None:
            self._live.publish(topic, self._schema_of_topic[topic], data, log_time_ns)

    def _drain_here(self) -> None:
        # Producers outrun the writer thread (only when feeding the recorder flat out, never at a
        # run's rates): write the queue on this thread rather than let it grow or hand the GIL to
        # and fro; on the main thread with Ctrl-C held back, as a chunk cut there would be lost.
        with _sigint_deferred(), self._lock:
            if self._writer is not None and self._error is None:
                self._drain(self._writer)

    def _enqueue_op(self, method: str, *args: Any) -> None:
        """Queue a call of the mcap writer's `method` (attachments, metadata) in message order."""
        self._check_open()
        self._queue.append((None, method, args))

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
        if self._closed or self._error is not None:
            self._check_open()
        queue = self._queue
        queue.append((entry[1], log_time_ns, data, _wall_ns()))
        if len(queue) > _MAX_QUEUED:
            self._drain_here()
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
            self._check_open()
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

    def table(self, table: Mapping[str, Any], time_s: float = 0.0) -> None:
        """Publish a flight-time table (the planner's table JSON) on /table and attach it."""
        _check_time(time_s, topics.TABLE)
        self._structured(topics.TABLE, time_s, {"time_s": time_s, "table": dict(table)}, topics.TABLE)
        with self._lock:
            self._tables += 1
            # named for the plan it is for, as the plans are: table.json for plan.json, table-r1.json for plan-r1.json
            revision = self._plan_revision + 1
            name = "table.json" if revision == 0 else f"table-r{revision}.json"
            if name in self._table_names:  # a second table for the same plan
                name = name.removesuffix(".json") + f"-{self._tables}.json"
            self._table_names.add(name)
        self.attach(name, encode_json(dict(table), name), "application/json", time_s=time_s)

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
        self._enqueue_op("add_attachment", time.time_ns(), log_time_ns, name, media_type, payload)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Add a metadata record `name` (values are written as strings)."""
        self._enqueue_op("add_metadata", name, {str(k): str(v) for k, v in data.items()})
