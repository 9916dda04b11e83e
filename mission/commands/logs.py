"""`avops logs info|report|plot|export`: inspect a run's MCAP log (registers on mission.cliapp.app)."""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Optional

import typer

from logs.errors import LogFileError, TasksNotExecutedError
from logs.export import ExportFormat, export_topic
from logs.reader import LogInfo, load_run, open_log
from logs.report import build_report, format_report
from mission.cliapp import app

logs_app = typer.Typer(help="Inspect an avops MCAP log: info, report, plot, export, layout.", no_args_is_help=True)
app.add_typer(logs_app, name="logs")

_FILE = typer.Argument(..., metavar="FILE", help="An MCAP file recorded by `avops run` (a truncated one works too).")


@contextlib.contextmanager
def _busy(what: str) -> Iterator[None]:
    """A spinner on stderr while a long read runs (only when stderr is a terminal)."""
    if not sys.stderr.isatty():
        yield
        return
    from rich.console import Console  # noqa: PLC0415 - only for terminals

    with Console(stderr=True).status(what):
        yield


@contextlib.contextmanager
def _shape_errors(file: Path) -> Iterator[None]:
    """A message the reader's schema checks let through but the report or the plots cannot use is bad input
    (exit 2, naming the file), not an internal error."""
    try:
        yield
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise LogFileError(f"{file}: expected messages as avops records them, found one the report cannot use "
                           f"({type(exc).__name__}: {exc})") from None


def _utc(ns: int) -> str:
    return dt.datetime.fromtimestamp(ns / 1e9, tz=dt.timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def format_info(info: LogInfo) -> str:
    """`avops logs info` text."""
    lines = [f"file: {info.path} ({info.size_bytes:,} bytes), {'complete' if info.complete else 'INCOMPLETE'}"]
    if info.missing:
        lines.append(f"missing: {info.missing}")
    lines.append(f"written by: {info.library}")
    if info.start_time_ns is not None and info.end_time_ns is not None:
        lines.append(
            f"time: {_utc(info.start_time_ns)} .. {_utc(info.end_time_ns)} "
            f"(mission {info.mission_time_s(info.start_time_ns):.3f} .. {info.mission_time_s(info.end_time_ns):.3f} s, "
            f"{(info.end_time_ns - info.start_time_ns) / 1e9:.3f} s)"
        )
    else:
        lines.append("time: no messages")
    lines.append(f"messages: {info.message_count:,} in {info.chunk_count} chunks")
    lines.append("channels:")
    width = max([len(c.topic) for c in info.channels] + [5])
    swidth = max([len(c.schema_name) for c in info.channels] + [6])
    for c in sorted(info.channels, key=lambda c: c.topic):
        lines.append(f"  {c.topic.ljust(width)}  {c.schema_name.ljust(swidth)}  {c.message_count:>9,}")
    lines.append("metadata:")
    for name, values in info.metadata.items():
        lines.append(f"  {name}:")
        for key, value in values.items():
            lines.append(f"    {key}: {value}")
    lines.append("attachments:")
    for a in info.attachments:
        lines.append(f"  {a.name} ({a.media_type}, {a.size_bytes:,} bytes)")
    return "\n".join(lines)


@logs_app.command("info")
def info_command(file: Path = _FILE) -> None:
    """Channels, schemas, message counts, time span, metadata and attachments; says what a truncated file lacks."""
    with _busy(f"reading {file}"):
        info = open_log(file).info()
    typer.echo(format_info(info))


@logs_app.command("report")
def report_command(
    file: Path = _FILE,
    as_json: bool = typer.Option(False, "--json", help="Print only the report JSON on stdout."),
    html_out: Optional[Path] = typer.Option(None, "--html", help="Also write the report as one self-contained HTML page "
                                            "(summary, tasks, map, vehicle lanes, altitude and airspeed; no network needed)."),
) -> None:
    """Plan against execution per task and vehicle, and a summary; exit 1 when a planned task was never executed."""
    with _busy(f"reading {file}"):
        run = load_run(file)
        with _shape_errors(file):
            report = build_report(run)
    if not report.tasks:
        # nothing planned and nothing done is no run to report on ("0/0 tasks executed" would read as success)
        lost = f": {report.missing}" if report.missing else ""
        raise LogFileError(f"{file}: expected a recorded run (a /plan message and its tasks), found no plan and no task{lost}")
    if html_out is not None:
        from logs.html import write_html  # noqa: PLC0415 - bokeh: only the command that writes a page pays for it

        with _busy(f"writing {html_out}"), _shape_errors(file):
            write_html(run, report, html_out)
    if as_json:
        typer.echo(json.dumps(report.to_json(), indent=1))
        if report.missing:
            print(f"note: the log is incomplete: {report.missing}", file=sys.stderr)
    else:
        typer.echo(format_report(report))
    missing = report.not_executed
    if missing:
        names = ", ".join(f"{t.target} {t.task} ({t.vehicle})" for t in missing)
        raise TasksNotExecutedError(f"{file}: {len(missing)} planned task(s) never executed: {names}")


@logs_app.command("plot")
def plot_command(
    file: Path = _FILE,
    out: Path = typer.Option(..., "--out", help="Directory for map.png, gantt.png and altitude_airspeed.png."),
) -> None:
    """Write PNGs: map of planned vs flown tracks, Gantt of planned windows vs executed times, altitude and airspeed."""
    with _busy(f"reading {file}"):
        run = load_run(file)  # bad files fail before matplotlib is imported
    from logs.plot import plot_run  # matplotlib costs ~1 s to import: only the command that draws pays it

    with _busy(f"drawing into {out}"), _shape_errors(file):
        plots = plot_run(run, out)
    for path in plots.paths:
        typer.echo(str(path))


@logs_app.command("export")
def export_command(
    file: Path = _FILE,
    topic: str = typer.Option(..., "--topic", help="Topic to export, or a glob such as '/vehicles/*/fix'."),
    fmt: ExportFormat = typer.Option(ExportFormat.CSV, "--format", help="csv (one column per field) or jsonl."),
    out: Path = typer.Option(..., "--out", help="Output file."),
) -> None:
    """Export one topic's messages to CSV or JSON Lines."""
    with _busy(f"exporting {topic} from {file}"):
        count = export_topic(file, topic, fmt, out)
    print(f"{count} messages of {topic} written to {out}", file=sys.stderr)


@logs_app.command("layout")
def layout_command(
    file: Path = _FILE,
    out: Path = typer.Option(..., "--out", help="Foxglove layout JSON to write (Layouts > Import from file)."),
) -> None:
    """Write a Foxglove layout for the run's vehicles: map of fixes and planned routes, altitude and airspeed, log, tasks."""
    from logs.files import atomic_write, check_output  # noqa: PLC0415
    from logs.layout import layout_json  # noqa: PLC0415
    from logs.events import planned_routes  # noqa: PLC0415

    with _busy(f"reading {file}"):
        run = load_run(file)
    _, targets = planned_routes(run)
    center = targets[sorted(targets)[0]] if targets else None
    check_output(out, file)
    atomic_write(out, layout_json(run.vehicles, center))
    typer.echo(str(out))
