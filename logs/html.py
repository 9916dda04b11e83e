"""The run report as one self-contained HTML page (Bokeh, its JavaScript inlined: no network needed to open it):
the summary, the task table, the map, the vehicle lanes and altitude/airspeed, interactive (pan, zoom, hover)."""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Any

import numpy as np
from bokeh.embed import components
from bokeh.layouts import column
from bokeh.models import ColumnDataSource, HoverTool, Legend, Range1d, Span
from bokeh.plotting import figure
from bokeh.resources import INLINE

from logs.events import RunEvents, events_of, lane_spans, local_frame, planned_routes, position_at, task_points, until, vehicle_colors
from logs.files import atomic_write, check_output
from logs.reader import RunLog
from logs.report import Report

# the page's sections, in order: (element id, heading)
SECTIONS = (("summary", "Summary"), ("tasks", "Tasks"), ("map", "Map"), ("gantt", "Vehicle lanes"),
            ("profile", "Altitude and airspeed"))
_DASH = ("dashed", "dotted", "dashdot", "dotdash", "dashed")
_TASK_GLYPHS = {"classify": "circle", "attack": "triangle", "verify": "square"}
_TOOLS = "pan,wheel_zoom,box_zoom,reset,save"


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _summary_html(report: Report) -> str:
    s = report.summary
    rows = [
        ("tasks executed", f"{s.tasks_executed} of {s.tasks_planned}"),
        ("makespan planned / executed, s", f"{_fmt(s.makespan_planned_s)} / {_fmt(s.makespan_executed_s)}"),
        ("inside the fuzzy window", f"{100 * s.coverage:.0f} %" if s.coverage is not None else "-"),
        ("at their height", f"{100 * s.height_coverage:.0f} %" if s.height_coverage is not None else "-"),
        ("median |error|", f"{100 * s.median_abs_error_rel:.2f} %" if s.median_abs_error_rel is not None else "-"),
        ("precedence and separation held", _fmt(s.precedence_ok)),
        ("replans", str(s.replans)),
    ]
    if report.missing:
        rows.append(("log incomplete", report.missing))
    body = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in rows)
    return f'<table class="summary">{body}</table>'


def _tasks_html(report: Report) -> str:
    head = ("target", "task", "vehicle", "planned s", "window [l, m, u] s", "executed s", "error s", "inside window",
            "planned alt m", "executed alt m", "at its height")
    rows = []
    for r in report.tasks:
        window = "-" if r.planned_s is None else "[" + ", ".join(f"{v:.1f}" for v in r.planned_s) + "]"
        cells = (r.target, r.task, r.executed_by or r.vehicle, _fmt(r.planned_time_s), window, _fmt(r.executed_s), _fmt(r.error_s),
                 _fmt(r.inside_window), _fmt(r.planned_alt_m), _fmt(r.executed_alt_m), _fmt(r.inside_height))
        off = ' class="off"' if r.executed_s is not None and not r.on_plan else ""
        rows.append(f"<tr{off}>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in cells) + "</tr>")
    header = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    return f'<table class="tasks"><thead><tr>{header}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def _map_plot(run: RunLog, report: Report, events: RunEvents) -> Any:
    routes, targets = planned_routes(run)
    frame = local_frame(run, targets)
    colors = vehicle_colors(run.vehicles)
    p = figure(title=f"km east/north of {frame.ref_name}", match_aspect=True, tools=_TOOLS, width=900, height=650,
               x_axis_label=f"km east of {frame.ref_name}", y_axis_label=f"km north of {frame.ref_name}")
    items: list[tuple[str, list]] = []
    for revision, tracks in routes:
        glyphs = []
        for name, xy in tracks.items():
            if len(xy):
                x, y = frame.km(xy[:, 1], xy[:, 0])
                glyphs.append(p.line(x, y, line_dash=_DASH[revision % len(_DASH)], color=colors.get(name, "gray"), line_width=1.5))
        items.append((f"plan r{revision}", glyphs))
    for name in run.vehicles:
        track = run.tracks.get(name)
        if track is None or not track.time_s:
            continue
        flown = until(track, events.end_s(name))
        x, y = frame.km(flown.lat_deg, flown.lon_deg)
        source = ColumnDataSource({"x": x, "y": y, "t": np.asarray(flown.time_s), "alt": np.asarray(flown.alt_m),
                                   "vehicle": [name] * len(x)})
        items.append((name, [p.line("x", "y", source=source, color=colors[name], line_width=2)]))
    for target, task, vehicle, lat, lon in task_points(run, report):
        x, y = frame.km(lat, lon)
        p.scatter([float(x)], [float(y)], marker=_TASK_GLYPHS.get(task, "star"), size=18, fill_alpha=0.0,
                  line_color=colors.get(vehicle, "black"), line_width=2)
    for name, (lat, lon) in targets.items():
        x, y = frame.km(lat, lon)
        p.scatter([float(x)], [float(y)], marker="x", size=14, line_width=3, color="black")
        p.text([float(x)], [float(y)], text=[name], x_offset=8, y_offset=-8, text_font_style="bold")
    if events.sink is not None:
        x, y = frame.km(*events.sink)
        items.append(("sink", [p.scatter([float(x)], [float(y)], marker="star", size=20, color="purple")]))
    lost = []
    for name, t in events.lost_s.items():
        track = run.tracks.get(name)
        if track is not None and track.time_s:
            lat, lon, _ = position_at(track, t)
            x, y = frame.km(lat, lon)
            lost.append(p.scatter([float(x)], [float(y)], marker="x", size=20, line_width=4, color="red"))
    if lost:
        items.append(("lost", lost))
    p.add_tools(HoverTool(tooltips=[("vehicle", "@vehicle"), ("t, s", "@t{0.0}"), ("alt AMSL, m", "@alt{0}")]))
    p.add_layout(Legend(items=items, click_policy="hide"), "right")
    return p


def _gantt_plot(run: RunLog, report: Report, events: RunEvents) -> Any:
    vehicles = run.vehicles
    colors = vehicle_colors(vehicles)
    p = figure(title="vehicle lanes", y_range=list(reversed(vehicles)), tools=_TOOLS, width=900, height=max(220, 70 * len(vehicles) + 90),
               x_axis_label="mission time, s")
    bars: dict[str, list] = {"vehicle": [], "left": [], "right": [], "kind": [], "color": []}
    for name in vehicles:
        for kind, t0, t1 in lane_spans(run, report, events, name):
            for key, value in zip(bars, (name, t0, t1, kind, colors[name] if kind == "transit" else "#999999")):
                bars[key].append(value)
    for hold in events.holds:
        for key, value in zip(bars, (hold.vehicle, hold.start_s, hold.end_s, "hold", "#ff7f0e")):
            bars[key].append(value)
    if bars["vehicle"]:
        p.hbar(y="vehicle", left="left", right="right", height=0.5, color="color", fill_alpha=0.55, source=ColumnDataSource(bars))
    tasks: dict[str, list] = {"vehicle": [], "t": [], "task": [], "target": [], "marker": [], "color": []}
    for r in report.tasks:
        v = r.executed_by or r.vehicle
        if r.executed_s is not None and v in colors:
            for key, value in zip(tasks, (v, r.executed_s, r.task, r.target, _TASK_GLYPHS.get(r.task, "star"), colors[v])):
                tasks[key].append(value)
    if tasks["t"]:
        p.scatter(x="t", y="vehicle", marker="marker", size=14, fill_color="color", line_color="black", source=ColumnDataSource(tasks))
        p.add_tools(HoverTool(tooltips=[("task", "@task @target"), ("by", "@vehicle"), ("at, s", "@t{0.0}")]))
    for t in events.lost_s.values():
        p.add_layout(Span(location=t, dimension="height", line_color="red", line_dash="dashed", line_width=2))
    for r in events.replans:
        p.add_layout(Span(location=r.time_s, dimension="height", line_color="gray", line_dash="dotted", line_width=2))
    return p


def _profile_plot(run: RunLog, events: RunEvents) -> Any:
    colors = vehicle_colors(run.vehicles)
    alt = figure(title="altitude AMSL, m", tools=_TOOLS, width=900, height=300)
    speed = figure(title="airspeed, m/s", tools=_TOOLS, width=900, height=300, x_range=alt.x_range, x_axis_label="mission time, s")
    for name in run.vehicles:
        end = events.end_s(name)
        track = run.tracks.get(name)
        if track is not None and track.time_s:
            flown = until(track, end)
            alt.line(list(flown.time_s), list(flown.alt_m), color=colors[name], legend_label=name, line_width=1.5)
        # as in the PNG: a terminated vehicle's airspeed 0 is not drawn (the line stops where it was expended)
        states = [s for s in run.states.get(name, ()) if isinstance(s.get("airspeed_m_s"), (int, float))
                  and (end is None or s["time_s"] <= end) and s.get("terminated") is not True]
        if states:
            speed.line([s["time_s"] for s in states], [s["airspeed_m_s"] for s in states], color=colors[name], legend_label=name,
                       line_width=1.5)
    for p in (alt, speed):
        if p.renderers:
            p.legend.click_policy = "hide"
    return column(alt, speed)


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1100px; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; }
table.tasks tr.off td { background: #fde2e2; }
section { margin-bottom: 2em; }
"""


def render_html(run: RunLog, report: Report) -> str:
    """The page's text: every section drawn from `run` and its `report`."""
    events = events_of(run)
    script, divs = components({"map": _map_plot(run, report, events), "gantt": _gantt_plot(run, report, events),
                               "profile": _profile_plot(run, events)})
    bodies = {"summary": _summary_html(report), "tasks": _tasks_html(report), **divs}
    title = html.escape(f"avops run report: {Path(run.info.path).name}")
    sections = "\n".join(f'<section id="{sid}"><h2>{html.escape(heading)}</h2>\n{bodies[sid]}\n</section>' for sid, heading in SECTIONS)
    return (f"<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{title}</title>\n"
            f"<style>{_STYLE}</style>\n{INLINE.render()}\n{script}\n</head>\n<body>\n<h1>{title}</h1>\n{sections}\n</body>\n</html>\n")


def write_html(run: RunLog, report: Report, path: str | os.PathLike[str]) -> Path:
    """Write the page to `path` atomically (never over the log itself); returns the path."""
    out = Path(path)
    check_output(out, run.info.path)
    atomic_write(out, render_html(run, report))
    return out
