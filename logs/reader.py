"""Reads avops MCAP logs: the summary when the file is whole, streaming every complete chunk when it is not (the only mcap reader)."""

from __future__ import annotations

import contextlib
import logging
import os
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import orjson
import zstandard
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary

from logs import limits, topics
from logs.errors import InputFileError, LimitError, LogFileError
from logs.files import require_regular

logger = logging.getLogger(__name__)

MCAP_MAGIC = bytes([0x89, 0x4D, 0x43, 0x41, 0x50, 0x30, 0x0D, 0x0A])
NS_PER_S = 1_000_000_000

# What reading an incomplete record can raise: short reads (EndOfFile, struct.error), a cut zstd
# frame, a chunk whose CRC no longer matches, a length beyond the file's end, a cut string.
_INCOMPLETE = (McapError, struct.error, zstandard.ZstdError, ValueError, EOFError)


class _Clamped:
    """The log file, refusing reads past its end (EOFError: a record cut short, or a crafted length field): a chunk's
    data or a string can declare any size, and a plain read(n) allocates n bytes before it finds the end of the file."""

    def __init__(self, f: Any, size: int) -> None:
        self._f = f
        self._read = f.read
        self._size = size
        self.seek = f.seek
        self.tell = f.tell

    def read(self, n: int = -1) -> bytes:
        if 0 <= n <= 65536:  # small fields (most reads: message index entries) cost no allocation worth checking
            return self._read(n)
        if n > self._size - self._f.tell():
            raise EOFError(f"a field of {n:,} bytes at byte {self._f.tell():,} runs past the end of the file ({self._size:,} bytes)")
        return self._f.read(n)

    def seekable(self) -> bool:
        return True


def _chunk_records(chunk: Chunk, cap: int, where: str) -> list[Any]:
    """The records of a chunk, decompressed into at most its declared size, which must be within `cap` (LimitError):
    a chunk of a few kB can declare, or decompress to, gigabytes."""
    size = chunk.uncompressed_size
    if size > cap:
        raise LimitError(f"{where}: declares {size:,} bytes uncompressed, above the limit of {cap:,} bytes per MCAP record "
                         f"({limits.ENV}=mcap_record_mib=N raises it)")
    if chunk.compression == "zstd" and zstandard.get_frame_parameters(chunk.data).content_size == size:
        # the frame says how big it is, and that is the declared size (within the cap): one call, as mcap does
        # (a one-shot decompress allocates whatever the frame header says, so that is checked first)
        data = zstandard.ZstdDecompressor().decompress(chunk.data)
    elif chunk.compression == "zstd":
        reader = zstandard.ZstdDecompressor().stream_reader(chunk.data, read_across_frames=True)
        parts, got = [], 0
        while got <= size:
            part = reader.read(size + 1 - got)
            if not part:
                break
            parts.append(part)
            got += len(part)
        data = parts[0] if len(parts) == 1 else b"".join(parts)  # one part (the usual case): no second copy
    elif chunk.compression == "lz4":
        import lz4.frame  # noqa: PLC0415 - avops writes zstd; lz4 chunks come from other writers

        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != size:
        raise ValueError(f"chunk decompresses to {'more' if len(data) > size else len(data)} bytes, not its declared {size}")
    return breakup_chunk(Chunk(compression="", data=data, message_end_time=chunk.message_end_time,
                               message_start_time=chunk.message_start_time, uncompressed_crc=chunk.uncompressed_crc,
                               uncompressed_size=size), validate_crc=True)


@dataclass(frozen=True)
class ChannelInfo:
    """One channel of a log: topic, schema name, encoding and how many messages it holds."""

    topic: str
    schema_name: str
    message_encoding: str
    message_count: int


@dataclass(frozen=True)
class AttachmentInfo:
    """An attachment's name, media type, size and log time (without its bytes)."""

    name: str
    media_type: str
    size_bytes: int
    log_time_ns: int


@dataclass(frozen=True)
class StoredAttachment:
    """An attachment with its bytes."""

    name: str
    media_type: str
    data: bytes
    log_time_ns: int


@dataclass(frozen=True)
class LogInfo:
    """What `avops logs info` shows: channels, counts, time span, metadata, attachments, completeness.

    `complete` is False for a file without its summary (a killed run); `missing` then says what
    is missing and how many trailing bytes were an incomplete record.
    """

    path: str
    size_bytes: int
    library: str
    complete: bool
    missing: str | None
    channels: tuple[ChannelInfo, ...]
    message_count: int
    chunk_count: int
    start_time_ns: int | None
    end_time_ns: int | None
    run_start_unix_ns: int | None
    metadata: dict[str, dict[str, str]] = field(hash=False)
    attachments: tuple[AttachmentInfo, ...]

    def mission_time_s(self, log_time_ns: int) -> float:
        """Mission seconds of a log time (relative to the run's start, else to the first message)."""
        zero = self.run_start_unix_ns if self.run_start_unix_ns is not None else (self.start_time_ns or 0)
        return (log_time_ns - zero) / NS_PER_S


class LogMessage(NamedTuple):
    """One message: its topic, log and publish times (ns since the Unix epoch) and its decoded JSON."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: Any


TopicSelector = Iterable[str] | Callable[[str], bool] | None


def _selector(select: TopicSelector) -> Callable[[str], bool]:
    if select is None:
        return lambda topic: True
    if callable(select):
        return select
    wanted = frozenset([select] if isinstance(select, str) else select)
    return wanted.__contains__


class LogFile:
    """An avops MCAP log opened for reading; checks on opening that it is one (LogFileError, exit 2).

    A whole file is read through its summary (statistics, chunk indexes); a file without one (a
    run that was killed) is read by streaming every complete chunk, and `info().missing` says
    what was lost. Messages come in file order, which is recording order.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._name = str(path)
        try:
            require_regular(self.path)
        except InputFileError as exc:  # a FIFO would block the open below; a directory or device is no log either
            raise LogFileError(str(exc).replace("a regular file", "an MCAP file", 1)) from None
        self._record_limit = limits.current().mcap_record_bytes
        try:
            self.size_bytes = self.path.stat().st_size
            with open(self.path, "rb") as f:
                head = f.read(len(MCAP_MAGIC))
        except FileNotFoundError:
            raise LogFileError(f"{self._name}: no such file") from None
        except PermissionError:
            raise LogFileError(f"{self._name}: permission denied") from None
        if self.size_bytes == 0:
            raise LogFileError(f"{self._name}: empty file, expected an MCAP file (it starts with the MCAP magic {MCAP_MAGIC.hex(' ')})")
        if head != MCAP_MAGIC:
            if MCAP_MAGIC.startswith(head):
                raise LogFileError(f"{self._name}: truncated in the header: only {len(head)} bytes of the MCAP magic")
            raise LogFileError(f"{self._name}: not an MCAP file: expected the magic {MCAP_MAGIC.hex(' ')}, found {head.hex(' ')}")
        self.complete = False
        self.header = self._read_header()
        self._summary = self._read_summary()
        self.complete = self._summary is not None
        self._check_avops()

    # -- opening -------------------------------------------------------------------------------

    def _read_header(self) -> Header:
        with self._open() as f:
            try:
                record = next(StreamReader(f, record_size_limit=self._record_size()).records)
            except (StopIteration, *_INCOMPLETE):
                raise LogFileError(
                    f"{self._name}: truncated in the header: expected a complete header record after the magic, "
                    f"found {self.size_bytes - len(MCAP_MAGIC)} bytes"
                ) from None
        if not isinstance(record, Header):
            raise LogFileError(f"{self._name}: not a valid MCAP file: expected a header record first, found {type(record).__name__}")
        return record

    @contextlib.contextmanager
    def _open(self) -> Iterator[_Clamped]:
        with open(self.path, "rb") as f:
            yield _Clamped(f, self.size_bytes)

    def _record_size(self) -> int:
        # no record is longer than the file, nor than the cap
        return min(self.size_bytes, self._record_limit)

    def _read_summary(self) -> Summary | None:
        with self._open() as f:
            f.seek(-len(MCAP_MAGIC), os.SEEK_END)
            if f.read() != MCAP_MAGIC:
                return None  # no closing magic: the writer never finished
            f.seek(0)
            try:
                return SeekingReader(f, record_size_limit=self._record_size()).get_summary()
            except (*_INCOMPLETE, OSError) as exc:
                logger.debug("%s: no readable summary (%s); streaming", self._name, exc)
                return None

    def _check_avops(self) -> None:
        if self.header.library.startswith(topics.LIBRARY_PREFIX):
            return
        channels = self._channel_schemas()
        if any(_is_avops_channel(t, s) for t, s in channels):
            return
        found = ", ".join(sorted({t for t, _ in channels})) or "no channels"
        raise LogFileError(
            f"{self._name}: not an avops log: expected avops channels ({topics.PLAN}, {topics.TASKS}, "
            f"/vehicles/<name>/fix, ...), found {found} (written by {self.header.library or 'an unnamed library'!r})"
        )

    def _channel_schemas(self) -> list[tuple[str, str]]:
        if self._summary is not None:
            schemas = self._summary.schemas
            return [(c.topic, schemas[c.schema_id].name if c.schema_id in schemas else "") for c in self._summary.channels.values()]
        schema_names: dict[int, str] = {}
        found: list[tuple[str, str]] = []
        for record in self._records(_Scan()):
            if isinstance(record, Schema):
                schema_names[record.id] = record.name
            elif isinstance(record, Channel):
                found.append((record.topic, schema_names.get(record.schema_id, "")))
        return found

    # -- streaming -----------------------------------------------------------------------------

    def _records(self, scan: _Scan) -> Iterator[Any]:
        """Every record in file order, chunks broken up; stops at the first incomplete record."""
        with self._open() as f:
            records = StreamReader(f, emit_chunks=True, record_size_limit=self._record_size()).records
            while True:
                try:
                    record = next(records)
                    inner = _chunk_records(record, self._record_limit, f"{self._name}: the chunk after byte {scan.good_bytes}") \
                        if type(record) is Chunk else None
                except StopIteration:
                    return
                except _INCOMPLETE as exc:
                    if self.complete:
                        # a file with its summary was closed properly: a bad record is damage, not a crash
                        raise LogFileError(f"{self._name}: corrupt record after byte {scan.good_bytes}: {type(exc).__name__}: {exc}") from None
                    scan.stopped(f.tell(), self.size_bytes, exc)
                    return
                scan.good_bytes = f.tell()
                if inner is None:
                    if type(record) is Footer:
                        scan.footer = True
                    elif type(record) is DataEnd:
                        scan.data_end = True
                    yield record
                else:
                    scan.chunks += 1
                    yield from inner

    def messages(self, select: TopicSelector = None, *, decode: bool = True) -> Iterator[LogMessage]:
        """Messages of the selected topics (names, or a predicate on the topic) in file order.

        With `decode` the data is the decoded JSON, else the raw bytes.
        """
        wanted = _selector(select)
        loads = orjson.loads
        channels: dict[int, str | None] = {}
        for record in self._records(_Scan()):
            kind = type(record)
            if kind is Message:
                topic = channels.get(record.channel_id)
                if topic is None:
                    continue
                if not decode:
                    yield LogMessage(topic, record.log_time, record.publish_time, record.data)
                    continue
                try:
                    data = loads(record.data)
                except orjson.JSONDecodeError as exc:
                    raise LogFileError(f"{self._name}: {topic}: message at log time {record.log_time}: expected JSON, found {exc}") from None
                yield LogMessage(topic, record.log_time, record.publish_time, data)
            elif kind is Channel:
                channels[record.id] = record.topic if wanted(record.topic) else None

    def info(self) -> LogInfo:
        """Channels, counts, time span, metadata and attachments; from the summary when there is one."""
        if self._summary is not None:
            return self._info_from_summary(self._summary)
        return self._info_from_scan()

    def _info_from_summary(self, summary: Summary) -> LogInfo:
        stats = summary.statistics
        counts = stats.channel_message_counts if stats is not None else {}
        channels = tuple(
            ChannelInfo(c.topic, summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "", c.message_encoding, counts.get(c.id, 0))
            for c in summary.channels.values()
        )
        with self._open() as f:
            metadata = {m.name: dict(m.metadata) for m in SeekingReader(f, record_size_limit=self._record_size()).iter_metadata()}
        attachments = tuple(AttachmentInfo(a.name, a.media_type, a.data_size, a.log_time) for a in summary.attachment_indexes)
        message_count = stats.message_count if stats is not None else sum(c.message_count for c in channels)
        return LogInfo(
            path=self._name,
            size_bytes=self.size_bytes,
            library=self.header.library,
            complete=True,
            missing=None,
            channels=channels,
            message_count=message_count,
            chunk_count=stats.chunk_count if stats is not None else len(summary.chunk_indexes),
            start_time_ns=stats.message_start_time if stats is not None and message_count else None,
            end_time_ns=stats.message_end_time if stats is not None and message_count else None,
            run_start_unix_ns=_run_start(metadata),
            metadata=metadata,
            attachments=attachments,
        )

    def _info_from_scan(self) -> LogInfo:
        scan = _Scan()
        schema_names: dict[int, str] = {}
        channels: dict[int, Channel] = {}
        counts: dict[int, int] = {}
        metadata: dict[str, dict[str, str]] = {}
        attachments: list[AttachmentInfo] = []
        start: int | None = None
        end: int | None = None
        for record in self._records(scan):
            kind = type(record)
            if kind is Message:
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                t = record.log_time
                if start is None or t < start:
                    start = t
                if end is None or t > end:
                    end = t
            elif kind is Channel:
                channels.setdefault(record.id, record)
            elif kind is Schema:
                schema_names.setdefault(record.id, record.name)
            elif kind is Metadata:
                metadata[record.name] = dict(record.metadata)
            elif kind is Attachment:
                attachments.append(AttachmentInfo(record.name, record.media_type, len(record.data), record.log_time))
        infos = tuple(
            ChannelInfo(c.topic, schema_names.get(c.schema_id, ""), c.message_encoding, counts.get(c.id, 0)) for c in channels.values()
        )
        return LogInfo(
            path=self._name,
            size_bytes=self.size_bytes,
            library=self.header.library,
            complete=False,
            missing=scan.describe(),
            channels=infos,
            message_count=sum(counts.values()),
            chunk_count=scan.chunks,
            start_time_ns=start,
            end_time_ns=end,
            run_start_unix_ns=_run_start(metadata),
            metadata=metadata,
            attachments=tuple(attachments),
        )

    def attachments(self) -> list[StoredAttachment]:
        """Every complete attachment with its bytes."""
        if self._summary is not None:
            with self._open() as f:
                return [StoredAttachment(a.name, a.media_type, a.data, a.log_time)
                        for a in SeekingReader(f, record_size_limit=self._record_size()).iter_attachments()]
        return [StoredAttachment(r.name, r.media_type, r.data, r.log_time) for r in self._records(_Scan()) if type(r) is Attachment]

    def metadata(self) -> dict[str, dict[str, str]]:
        """Every metadata record, by name."""
        return self.info().metadata if self._summary is not None else {
            r.name: dict(r.metadata) for r in self._records(_Scan()) if type(r) is Metadata
        }


class _Scan:
    """What a streaming pass saw: how far it got and why it stopped."""

    def __init__(self) -> None:
        self.good_bytes = 0
        self.chunks = 0
        self.footer = False
        self.data_end = False
        self.stop_reason: str | None = None
        self.size_bytes = 0

    def stopped(self, position: int, size_bytes: int, exc: BaseException) -> None:
        self.size_bytes = size_bytes
        self.stop_reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__

    def describe(self) -> str:
        lost = max(0, self.size_bytes - self.good_bytes)
        parts = ["no summary or footer (the recording was not closed)"]
        if lost:
            parts.append(f"the last {lost} bytes (from byte {self.good_bytes}) are an incomplete record and were skipped")
        else:
            parts.append(f"the file ends after a complete record at byte {self.good_bytes}")
        return "; ".join(parts)


def _is_avops_channel(topic: str, schema_name: str) -> bool:
    try:
        return topics.schema_name_for(topic) == schema_name
    except KeyError:
        return False


def _run_start(metadata: dict[str, dict[str, str]]) -> int | None:
    value = metadata.get(topics.RUN_METADATA, {}).get(topics.START_UNIX_NS_KEY)
    try:
        return int(value) if value is not None else None
    except ValueError:
        return None


def open_log(path: str | os.PathLike[str]) -> LogFile:
    """Open an avops MCAP log for reading (LogFileError, exit code 2, when it is not one)."""
    return LogFile(path)


@dataclass(frozen=True)
class Track:
    """One vehicle's recorded fixes in time order: mission seconds, degrees, metres."""

    time_s: tuple[float, ...]
    lat_deg: tuple[float, ...]
    lon_deg: tuple[float, ...]
    alt_m: tuple[float, ...]


@dataclass(frozen=True)
class RunLog:
    """A recorded run decoded for the report and plots (MAVLink traffic only counted).

    `plans` are the /plan messages (time_s, revision, reason, clock_s, vehicle_names,
    target_names, plan) in order; `tasks` the /tasks events; `routes` the parsed GeoJSON
    of each /routes message; `states[vehicle]` the /vehicles/<vehicle>/state messages.
    """

    info: LogInfo
    plans: tuple[dict[str, Any], ...]
    tables: tuple[dict[str, Any], ...]
    tasks: tuple[dict[str, Any], ...]
    routes: tuple[dict[str, Any], ...]
    logs: tuple[dict[str, Any], ...]
    tracks: dict[str, Track] = field(hash=False)
    states: dict[str, tuple[dict[str, Any], ...]] = field(hash=False)
    mavlink_counts: dict[str, int] = field(hash=False)

    @property
    def vehicles(self) -> list[str]:
        """Every vehicle that has a channel, sorted."""
        names = set(self.tracks) | set(self.states) | set(self.mavlink_counts)
        for plan in self.plans:
            names.update(plan.get("vehicle_names", []))
        return sorted(names)


def _not_mavlink(topic: str) -> bool:
    parsed = topics.parse_topic(topic)
    return parsed is not None and parsed.kind is not topics.VehicleTopic.MAVLINK


# the report and the plots rely on these channels' schemas: a message that does not fit is bad input, said with its field
_CHECKED = {topics.PLAN: "avops.Plan", topics.TABLE: "avops.Table", topics.TASKS: "avops.TaskEvent"}
_VALIDATORS: dict[str, Any] = {}


def _check_message(schema_name: str, data: dict[str, Any], where: str) -> None:
    import jsonschema  # noqa: PLC0415 - only the few structured messages need it

    validator = _VALIDATORS.get(schema_name)
    if validator is None:
        validator = _VALIDATORS[schema_name] = jsonschema.Draft202012Validator(topics.schema(schema_name))
    error = jsonschema.exceptions.best_match(validator.iter_errors(data))
    if error is not None:
        field = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in error.absolute_path).lstrip(".")
        raise LogFileError(f"{where}: {field or '(message)'}: expected what {schema_name} allows, found {error.message}")


def load_run(path: str | os.PathLike[str]) -> RunLog:
    """Read a recorded run (whole or truncated) into a RunLog."""
    log = open_log(path)
    info = log.info()
    plans: list[dict[str, Any]] = []
    tables: list[dict[str, Any]] = []
    tasks: list[dict[str, Any]] = []
    routes: list[dict[str, Any]] = []
    lines: list[dict[str, Any]] = []
    fixes: dict[str, list[tuple[float, float, float, float]]] = {}
    states: dict[str, list[dict[str, Any]]] = {}
    for message in log.messages(_not_mavlink):
        topic, data = message.topic, message.data
        where = f"{path}: {topic}: message at log time {message.log_time_ns}"
        try:
            if not isinstance(data, dict):
                raise LogFileError(f"{where}: expected a JSON object, found {type(data).__name__ if data is not None else 'null'}")
            if topic in _CHECKED:
                _check_message(_CHECKED[topic], data, where)
            if topic == topics.PLAN:
                plans.append(data)
            elif topic == topics.TASKS:
                tasks.append(data)
            elif topic == topics.TABLE:
                tables.append(data)
            elif topic == topics.ROUTES:
                geojson = orjson.loads(data["geojson"])
                if not isinstance(geojson, dict) or not isinstance(geojson.get("features", []), list):
                    raise LogFileError(f"{where}: geojson: expected a GeoJSON FeatureCollection, found {type(geojson).__name__}")
                routes.append(geojson)
            elif topic == topics.LOG:
                lines.append(data)
            else:
                parsed = topics.parse_topic(topic)
                assert parsed is not None and parsed.vehicle is not None
                if parsed.kind is topics.VehicleTopic.FIX:
                    time_s = data.get("time_s")
                    if time_s is None:
                        time_s = info.mission_time_s(message.log_time_ns)
                    row = (time_s, data["latitude"], data["longitude"], data["altitude"])
                    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in row):
                        raise LogFileError(f"{where}: expected numbers time_s, latitude, longitude, altitude, found {row}")
                    fixes.setdefault(parsed.vehicle, []).append(row)
                else:
                    if not isinstance(data.get("time_s", 0.0), (int, float)):
                        raise LogFileError(f"{where}: time_s: expected a number, found {data.get('time_s')!r}")
                    states.setdefault(parsed.vehicle, []).append(data)
        except (KeyError, TypeError, orjson.JSONDecodeError) as exc:
            raise LogFileError(f"{where}: expected the channel's schema, found {type(exc).__name__}: {exc}") from None
    tracks = {}
    for vehicle, rows in fixes.items():
        rows.sort(key=lambda row: row[0])
        t, lat, lon, alt = zip(*rows)
        tracks[vehicle] = Track(t, lat, lon, alt)
    mavlink_counts = {}
    for channel in info.channels:
        parsed = topics.parse_topic(channel.topic)
        if parsed is not None and parsed.kind is topics.VehicleTopic.MAVLINK:
            mavlink_counts[parsed.vehicle] = channel.message_count
    return RunLog(
        info=info,
        plans=tuple(sorted(plans, key=lambda p: (p.get("revision", 0), p.get("time_s", 0.0)))),
        tables=tuple(tables),
        tasks=tuple(tasks),
        routes=tuple(routes),
        logs=tuple(lines),
        tracks=tracks,
        states={v: tuple(sorted(rows, key=lambda r: r.get("time_s", 0.0))) for v, rows in states.items()},
        mavlink_counts=mavlink_counts,
    )
