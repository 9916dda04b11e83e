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
from bokeh.models import Arrow, ColumnDataSource, HoverTool, Legend, NormalHead
from bokeh.plotting import figure
from bokeh.resources import INLINE
from bokeh.transform import dodge

from logs.events import RunEvents, events_of, lane_spans, local_frame, precedence_links, planned_routes, position_at, task_points, until, vehicle_colors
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
    holds = []
    for hold in events.holds:  # where each hold began, as map.png rings it
        track = run.tracks.get(hold.vehicle)
        if track is not None and track.time_s:
            lat, lon, _ = position_at(track, hold.start_s)
            x, y = frame.km(lat, lon)
            holds.append(p.scatter([float(x)], [float(y)], marker="circle", size=16, fill_alpha=0.0, line_color="#ff7f0e", line_width=3))
    if holds:
        items.append(("hold", holds))
    p.add_tools(HoverTool(tooltips=[("vehicle", "@vehicle"), ("t, s", "@t{0.0}"), ("alt AMSL, m", "@alt{0}")]))
    p.add_layout(Legend(items=items, click_policy="hide"), "right")
    return p


_KIND_COLOR = {"hold": "#ff7f0e", "loiter": "#999999"}
_KIND_LABEL = {"transit": "transit (vehicle colour)", "hold": "hold", "loiter": "sink loiter"}


def _gantt_plot(run: RunLog, report: Report, events: RunEvents) -> Any:
    """The vehicle lanes as in gantt.png: transit, hold and sink-loiter bars, each task on its lane with its planned
    window [l, u] above it, precedence arrows between vehicles, the loss and replan instants, a legend (click hides)."""
    vehicles = run.vehicles
    colors = vehicle_colors(vehicles)
    p = figure(title="vehicle lanes", y_range=list(reversed(vehicles)), tools=_TOOLS, width=1080, height=max(260, 70 * len(vehicles) + 130),
               x_axis_label="mission time, s")
    items: list[tuple[str, list]] = []
    bars: dict[str, dict[str, list]] = {kind: {"vehicle": [], "left": [], "right": [], "color": []} for kind in _KIND_LABEL}
    for name in vehicles:
        for kind, t0, t1 in lane_spans(run, report, events, name):
            for key, value in zip(bars[kind], (name, t0, t1, _KIND_COLOR.get(kind, colors[name]))):
                bars[kind][key].append(value)
    for hold in events.holds:
        for key, value in zip(bars["hold"], (hold.vehicle, hold.start_s, hold.end_s, _KIND_COLOR["hold"])):
            bars["hold"][key].append(value)
    for kind, data in bars.items():
        if data["vehicle"]:
            bar = p.hbar(y="vehicle", left="left", right="right", height=0.5, color="color", fill_alpha=0.9 if kind == "hold" else 0.55,
                         source=ColumnDataSource(data))
            items.append((_KIND_LABEL[kind], [bar]))
    above = dodge("vehicle", 0.36, range=p.y_range)  # the planned window just above the lane, as in the PNG
    windows: dict[str, list] = {"vehicle": [], "l": [], "m": [], "u": [], "color": []}
    tasks: dict[str, dict[str, list]] = {}
    for r in report.tasks:
        v = r.executed_by or r.vehicle
        if v not in colors:
            continue
        if r.planned_s is not None:
            for key, value in zip(windows, (v, *r.planned_s, colors[v])):
                windows[key].append(value)
        if r.executed_s is not None:
            row = tasks.setdefault(r.task, {"vehicle": [], "t": [], "task": [], "target": [], "color": [], "edge": []})
            for key, value in zip(row, (v, r.executed_s, r.task, r.target, colors[v], "red" if r.inside_window is False else "black")):
                row[key].append(value)
    if windows["vehicle"]:
        source = ColumnDataSource(windows)
        segments = p.segment(x0="l", x1="u", y0=above, y1=above, line_color="color", line_width=3, source=source)
        ticks = p.scatter(x="m", y=above, marker="dash", angle=np.pi / 2, size=10, line_color="black", source=source)
        items.append(("planned window [l, u], | planned", [segments, ticks]))
    for task, row in tasks.items():
        marks = p.scatter(x="t", y="vehicle", marker=_TASK_GLYPHS.get(task, "star"), size=14, fill_color="color", line_color="edge",
                          line_width=2, source=ColumnDataSource(row))
        items.append((task, [marks]))
    if tasks:
        p.add_tools(HoverTool(tooltips=[("task", "@task @target"), ("by", "@vehicle"), ("at, s", "@t{0.0}")],
                              renderers=[r for label, rs in items if label in tasks for r in rs]))
    # BokehJS draws annotations at numbers only: a lane's factor sits at k + 0.5, k counted from the bottom
    lane_y = {name: len(vehicles) - k - 0.5 for k, name in enumerate(vehicles)}
    links: dict[str, list] = {"x0": [], "y0": [], "x1": [], "y1": []}
    for link in precedence_links(report):
        if link.vehicle in lane_y and link.next_vehicle in lane_y:
            for key, value in zip(links, (link.time_s, lane_y[link.vehicle], link.next_time_s, lane_y[link.next_vehicle])):
                links[key].append(value)
    if links["x0"]:
        source = ColumnDataSource(links)
        shafts = p.segment(x0="x0", y0="y0", x1="x1", y1="y1", line_color="#404040", line_width=1.5, source=source)
        p.add_layout(Arrow(end=NormalHead(size=9, fill_color="#404040", line_color="#404040"), line_alpha=0.0, x_start="x0", y_start="y0",
                           x_end="x1", y_end="y1", source=source))
        items.append(("precedence (between vehicles)", [shafts]))
    # the loss and replan instants across every lane, as glyphs: a legend entry each, hidden by a click
    for label, times, style in (("vehicle lost", list(events.lost_s.values()), dict(line_color="red", line_dash="dashed")),
                                ("replan", [r.time_s for r in events.replans], dict(line_color="gray", line_dash="dotted"))):
        if times:
            items.append((label, [p.segment(x0=times, x1=times, y0=[0.0] * len(times), y1=[float(len(vehicles))] * len(times),
                                            line_width=2, **style)]))
    p.add_layout(Legend(items=items, click_policy="hide"), "right")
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
