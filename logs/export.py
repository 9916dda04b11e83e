"""Exports one topic (or a glob of topics) of a recorded run to CSV or JSON Lines (`avops logs export`)."""

from __future__ import annotations

import csv
import enum
import fnmatch
import os
from pathlib import Path
from typing import Any

import orjson

from logs.errors import TopicError
from logs.files import atomic_open, check_output
from logs.reader import open_log


class ExportFormat(enum.Enum):
    """Output formats of `avops logs export`."""

    CSV = "csv"
    JSONL = "jsonl"


def _flatten(value: Any, prefix: str, out: dict[str, Any]) -> None:
    # nested objects become dotted columns; lists stay one cell of JSON text
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(item, f"{prefix}.{key}" if prefix else str(key), out)
    elif isinstance(value, list):
        out[prefix] = orjson.dumps(value).decode("utf-8")
    else:
        out[prefix] = value


def export_topic(path: str | os.PathLike[str], topic: str, fmt: ExportFormat, out: str | os.PathLike[str]) -> int:
    """Write the messages of `topic` (exact name or glob such as /vehicles/*/fix) to `out`; returns how many.

    CSV has the columns topic, log_time_ns, publish_time_ns and one per (dotted) field;
    JSON Lines one object {topic, log_time_ns, publish_time_ns, message} per line. `out` is replaced only once the
    export is whole (OutputError, exit 2, when it is the log itself).
    """
    check_output(out, path)
    log = open_log(path)
    names = [c.topic for c in log.info().channels]
    chosen = {n for n in names if n == topic or fnmatch.fnmatchcase(n, topic)}
    if not chosen:
        raise TopicError(f"{path}: --topic: expected one of {', '.join(sorted(names)) or '(no channels)'}, found {topic!r}")
    messages = log.messages(chosen)
    count = 0
    target = Path(out)
    if fmt is ExportFormat.JSONL:
        with atomic_open(target, "wb") as f:
            for m in messages:
                f.write(orjson.dumps({"topic": m.topic, "log_time_ns": m.log_time_ns, "publish_time_ns": m.publish_time_ns, "message": m.data}))
                f.write(b"\n")
                count += 1
        return count
    rows: list[dict[str, Any]] = []
    columns: dict[str, None] = {"topic": None, "log_time_ns": None, "publish_time_ns": None}
    for m in messages:
        row: dict[str, Any] = {"topic": m.topic, "log_time_ns": m.log_time_ns, "publish_time_ns": m.publish_time_ns}
        _flatten(m.data, "", row)
        columns.update(dict.fromkeys(row))
        rows.append(row)
    with atomic_open(target, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(columns), restval="")
        writer.writeheader()
        writer.writerows(rows)
    return len(rows)
