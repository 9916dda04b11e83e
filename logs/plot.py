"""Pictures of a recorded run with matplotlib (Agg): map of tracks, Gantt of task times, altitude and airspeed."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; never a window, whatever the environment says
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from logs.errors import OutputError  # noqa: E402
from logs.events import RunEvents, events_of, vehicle_colors, lane_spans, precedence_links, local_frame, planned_routes, position_at, task_points, until  # noqa: E402
from logs.files import atomic_open, check_output  # noqa: E402
from logs.reader import RunLog  # noqa: E402
from logs.report import Report, build_report  # noqa: E402

MAP_PNG = "map.png"
GANTT_PNG = "gantt.png"
PROFILE_PNG = "altitude_airspeed.png"
_DPI = 110
_TASK_MARKERS = {"classify": "o", "attack": "^", "verify": "s"}


@dataclass(frozen=True)
class MapExtent:
    """The map's axis limits in degrees (x is longitude, y latitude)."""

    lon_min_deg: float
    lon_max_deg: float
    lat_min_deg: float
    lat_max_deg: float

    def covers(self, lat_deg: float, lon_deg: float) -> bool:
        """True when the point lies within the limits."""
        return self.lon_min_deg <= lon_deg <= self.lon_max_deg and self.lat_min_deg <= lat_deg <= self.lat_max_deg


@dataclass(frozen=True)
class Plots:
    """The files written and the map's extent."""

    map_png: Path
    gantt_png: Path
    profile_png: Path
    map_extent: MapExtent

    @property
    def paths(self) -> tuple[Path, Path, Path]:
        """The three PNG files."""
        return (self.map_png, self.gantt_png, self.profile_png)


def _save(fig: Any, path: Path) -> None:
    with atomic_open(path, "wb") as f:  # a reader never sees half a PNG; a failed drawing leaves the old one
        fig.savefig(f, format="png", dpi=_DPI)


def _colors(names: list[str]) -> dict[str, str]:
    return vehicle_colors(names)


# the planned route of each plan revision: r0 dashed, r1 dotted, r2 dash-dot, ... (the flown track is solid)
_REVISION_STYLES = ("--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)))
_HOLD_COLOR = "tab:orange"
_LOITER_COLOR = "0.6"
_LOST_COLOR = "tab:red"


def _revision_style(revision: int) -> Any:
    return _REVISION_STYLES[revision % len(_REVISION_STYLES)]


def map_figure(run: RunLog, report: Report, events: RunEvents) -> tuple[Figure, MapExtent]:
    """The map in km east/north of the first target: each plan revision's route (r0 dashed, r1 dotted, ...), the
    flown tracks (solid, up to where the vehicle was expended or lost), targets, task points, the sink, losses and
    holds. Artists carry gids ("target:t1", "sink", "lost:uav2", "hold:uav4", "plan:r1:uav1", "flown:uav1")."""
    vehicles = run.vehicles
    colors = _colors(vehicles)
    routes, targets = planned_routes(run)
    frame = local_frame(run, targets)
    fig, ax = plt.subplots(figsize=(11, 8))
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []

    def draw(lat: Any, lon: Any, *args: Any, gid: str, **kwargs: Any) -> None:
        x, y = frame.km(lat, lon)
        (line,) = ax.plot(x, y, *args, **kwargs)
        line.set_gid(gid)
        xs.append(np.atleast_1d(x))
        ys.append(np.atleast_1d(y))

    for revision, tracks in routes:
        for name in vehicles:
            xy = tracks.get(name)
            if xy is not None and len(xy):
                draw(xy[:, 1], xy[:, 0], linestyle=_revision_style(revision), linewidth=1.1, color=colors[name], alpha=0.85,
                     gid=f"plan:r{revision}:{name}")
    for name in vehicles:
        track = run.tracks.get(name)
        if track is None or not track.time_s:
            continue
        flown = until(track, events.end_s(name))
        draw(flown.lat_deg, flown.lon_deg, linewidth=1.7, color=colors[name], gid=f"flown:{name}")
        draw(flown.lat_deg[0], flown.lon_deg[0], marker=">", color=colors[name], markersize=7, linestyle="none", gid=f"start:{name}")
        if name in events.lost_s:
            lat, lon, _ = position_at(track, events.lost_s[name])
            draw(lat, lon, marker="x", color=_LOST_COLOR, markersize=14, markeredgewidth=3, linestyle="none", zorder=6, gid=f"lost:{name}")
            x, y = frame.km(lat, lon)
            ax.annotate(f"{name} lost", (float(x), float(y)), textcoords="offset points", xytext=(8, -12), color=_LOST_COLOR, fontsize=9)
    for hold in events.holds:
        track = run.tracks.get(hold.vehicle)
        if track is not None and track.time_s:
            lat, lon, _ = position_at(track, hold.start_s)
            draw(lat, lon, marker="o", markersize=11, markerfacecolor="none", markeredgecolor=_HOLD_COLOR, markeredgewidth=2.2,
                 linestyle="none", zorder=5, gid=f"hold:{hold.vehicle}")
    for target, task, vehicle, lat, lon in task_points(run, report):
        # hollow and wider than the target's X, which is drawn over them: both stay visible
        draw(lat, lon, marker=_TASK_MARKERS.get(task, "*"), markerfacecolor="none", markeredgecolor=colors.get(vehicle, "black"),
             markersize=20, markeredgewidth=1.8, linestyle="none", zorder=4, gid=f"task:{target}:{task}")
    for name, (lat, lon) in targets.items():
        # above the task markers (drawn last, higher zorder, a white edge): the X stays visible under a pass
        draw(lat, lon, marker="X", color="black", markeredgecolor="white", markersize=11, linestyle="none", zorder=7, gid=f"target:{name}")
        x, y = frame.km(lat, lon)
        ax.annotate(name, (float(x), float(y)), textcoords="offset points", xytext=(8, 8), fontsize=10, weight="bold", zorder=8)
    if events.sink is not None:
        draw(*events.sink, marker="*", color="tab:purple", markeredgecolor="black", markersize=16, linestyle="none", zorder=7, gid="sink")
        x, y = frame.km(*events.sink)
        ax.annotate("sink", (float(x), float(y)), textcoords="offset points", xytext=(10, -4), fontsize=9, color="tab:purple")

    all_x, all_y = (np.concatenate(xs), np.concatenate(ys)) if xs else (np.zeros(1), np.zeros(1))
    # equal km on both axes: the data with a margin; the axes box takes the shape of the limits
    half_x, half_y = max(0.55 * float(np.ptp(all_x)), 0.05), max(0.55 * float(np.ptp(all_y)), 0.05)
    mid_x, mid_y = 0.5 * float(all_x.min() + all_x.max()), 0.5 * float(all_y.min() + all_y.max())
    ax.set_xlim(mid_x - half_x, mid_x + half_x)
    ax.set_ylim(mid_y - half_y, mid_y + half_y)
    ax.set_aspect("equal", adjustable="box")
    # the figure takes the map's shape (the legend beside it), so a wide map is not a strip in a square nor a
    # tall one a column between white bands
    ratio = half_y / half_x
    height = min(10.0, max(5.0, 8.5 * ratio + 1.2))
    fig.set_size_inches(min(11.0, max(6.0, (height - 1.2) / ratio + 2.2)), height)
    ax.set_xlabel(f"km east of {frame.ref_name} ({frame.ref_lat_deg:.5f}, {frame.ref_lon_deg:.5f})")
    ax.set_ylabel(f"km north of {frame.ref_name}")
    ax.set_title("Planned routes per plan revision and flown tracks")
    ax.grid(True, alpha=0.3)

    handles = [Line2D([], [], color=colors[n], linewidth=2.5, label=n) for n in vehicles]
    handles.append(Line2D([], [], color="black", linewidth=1.7, label="flown"))
    handles += [Line2D([], [], color="black", linewidth=1.1, linestyle=_revision_style(r), label=f"plan r{r}") for r, _ in routes]
    handles += [Line2D([], [], marker=m, linestyle="none", markerfacecolor="none", markeredgecolor="gray", label=t)
                for t, m in _TASK_MARKERS.items()]
    handles.append(Line2D([], [], marker="X", linestyle="none", color="black", markersize=10, label="target"))
    if events.sink is not None:
        handles.append(Line2D([], [], marker="*", linestyle="none", color="tab:purple", markeredgecolor="black", markersize=12, label="sink"))
    if events.lost_s:
        handles.append(Line2D([], [], marker="x", linestyle="none", color=_LOST_COLOR, markeredgewidth=3, markersize=10, label="lost"))
    if events.holds:
        handles.append(Line2D([], [], marker="o", linestyle="none", markerfacecolor="none", markeredgecolor=_HOLD_COLOR,
                              markeredgewidth=2, markersize=9, label="hold"))
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    fig.canvas.draw()
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    lat0, lon0 = frame.degrees(x0, y0)
    lat1, lon1 = frame.degrees(x1, y1)
    return fig, MapExtent(float(lon0), float(lon1), float(lat0), float(lat1))


def gantt_figure(run: RunLog, report: Report, events: RunEvents) -> Figure:
    """One lane per vehicle: transit, hold and sink-loiter segments, its executed tasks (classify o, attack ^, verify s;
    red edge outside the window) on their planned windows, precedence arrows between vehicles, the loss and replan
    instants, and a legend. Artists carry gids ("lane:uav1:transit", "task:t1:attack", "arrow:t1:classify>attack",
    "lost:uav2", "replan:r1")."""
    vehicles = run.vehicles
    colors = _colors(vehicles)
    lane = {name: k for k, name in enumerate(vehicles)}
    fig, ax = plt.subplots(figsize=(11, max(3.2, 0.75 * len(vehicles) + 2.2)))
    times: list[float] = [0.0]
    for name in vehicles:
        y = lane[name]
        for kind, t0, t1 in lane_spans(run, report, events, name):
            bar = ax.barh(y, max(t1 - t0, 1e-9), left=t0, height=0.5, color=colors[name] if kind == "transit" else _LOITER_COLOR,
                          alpha=0.45 if kind == "transit" else 0.6, edgecolor=colors[name], linewidth=0.8)
            bar.patches[0].set_gid(f"lane:{name}:{kind}")
            times += [t0, t1]
    for hold in events.holds:
        if hold.vehicle in lane:
            bar = ax.barh(lane[hold.vehicle], max(hold.end_s - hold.start_s, 1e-9), left=hold.start_s, height=0.5,
                          color=_HOLD_COLOR, hatch="//", edgecolor="black", linewidth=0.6)
            bar.patches[0].set_gid(f"lane:{hold.vehicle}:hold")
    for row in report.tasks:
        vehicle = row.executed_by or row.vehicle
        if vehicle not in lane:
            continue
        y = lane[vehicle]
        if row.planned_s is not None:
            l, m, u = row.planned_s
            ax.plot([l, u], [y - 0.36, y - 0.36], color=colors[vehicle], linewidth=3, solid_capstyle="butt", alpha=0.9)
            ax.plot([m], [y - 0.36], marker="|", color="black", markersize=9)
            times += [l, u]
        if row.executed_s is not None:
            (mark,) = ax.plot(row.executed_s, y, marker=_TASK_MARKERS.get(row.task, "*"), markersize=10, linestyle="none",
                              markerfacecolor=colors[vehicle], markeredgewidth=1.8,
                              markeredgecolor=_LOST_COLOR if row.inside_window is False else "black", zorder=5)
            mark.set_gid(f"task:{row.target}:{row.task}")
            times.append(row.executed_s)
    for link in precedence_links(report):
        if link.vehicle in lane and link.next_vehicle in lane:
            arrow = ax.annotate("", xy=(link.next_time_s, lane[link.next_vehicle]), xytext=(link.time_s, lane[link.vehicle]), zorder=4,
                                arrowprops=dict(arrowstyle="-|>", color="0.25", linewidth=1.2, shrinkA=6, shrinkB=6))
            arrow.set_gid(f"arrow:{link.target}:{link.task}>{link.next_task}")
    top = len(vehicles) - 0.4
    for name, t in events.lost_s.items():
        line = ax.axvline(t, color=_LOST_COLOR, linestyle="--", linewidth=1.3)
        line.set_gid(f"lost:{name}")
        ax.text(t, top, f" {name} lost", color=_LOST_COLOR, fontsize=8, va="bottom", rotation=0)
        times.append(t)
    for r in events.replans:
        line = ax.axvline(r.time_s, color="0.35", linestyle=":", linewidth=1.5)
        line.set_gid(f"replan:r{r.revision}")
        ax.text(r.time_s, top + 0.35, f" plan r{r.revision}", color="0.25", fontsize=8, va="bottom")
        times.append(r.time_s)
    span = max(times) - min(times)
    ax.set_xlim(min(times) - 0.02 * span, max(times) + 0.04 * span + 1.0)
    room = 0.9 if events.lost_s or events.replans else 0.0  # below the lanes: the loss and replan labels
    ax.set_ylim(len(vehicles) - 0.5 + room, -0.8)
    ax.set_yticks(range(len(vehicles)))
    ax.set_yticklabels(vehicles)
    ax.set_xlabel("mission time, s")
    ax.set_title("Vehicle lanes: transit, holds, sink loiter; tasks on their planned windows; precedence between vehicles")
    ax.grid(True, axis="x", alpha=0.3)
    handles = [Patch(facecolor="0.8", edgecolor="0.3", label="transit (vehicle colour)"),
               Patch(facecolor=_HOLD_COLOR, hatch="//", edgecolor="black", label="hold"),
               Patch(facecolor=_LOITER_COLOR, edgecolor="0.3", label="sink loiter")]
    handles += [Line2D([], [], marker=m, linestyle="none", markerfacecolor="0.8", markeredgecolor="black", markersize=9, label=t)
                for t, m in _TASK_MARKERS.items()]
    handles += [Line2D([], [], color="0.5", linewidth=3, label="planned window [l, u], | planned"),
                Line2D([], [], marker="o", linestyle="none", markerfacecolor="0.8", markeredgecolor=_LOST_COLOR, markeredgewidth=1.8,
                       label="outside its window"),
                Line2D([], [], color="0.25", marker=">", markersize=5, label="precedence (between vehicles)")]
    if events.lost_s:
        handles.append(Line2D([], [], color=_LOST_COLOR, linestyle="--", label="vehicle lost"))
    if events.replans:
        handles.append(Line2D([], [], color="0.35", linestyle=":", linewidth=1.5, label="replan"))
    ax.legend(handles=handles, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=4, frameon=False)
    fig.tight_layout()
    return fig


def profile_figure(run: RunLog, events: RunEvents) -> Figure:
    """Altitude AMSL (from the fixes) and airspeed (from the states) of every vehicle against mission time, each line
    stopping where its vehicle was expended or lost (marked x). Lines carry gids ("alt:uav1", "speed:uav1")."""
    vehicles = run.vehicles
    colors = _colors(vehicles)
    fig, (ax_alt, ax_speed) = plt.subplots(2, 1, sharex=True, figsize=(10, 7))
    for name in vehicles:
        end = events.end_s(name)
        track = run.tracks.get(name)
        if track is not None and track.time_s:
            flown = until(track, end)
            (line,) = ax_alt.plot(flown.time_s, flown.alt_m, color=colors[name], label=name, linewidth=1.2)
            line.set_gid(f"alt:{name}")
            if end is not None:
                ax_alt.plot(flown.time_s[-1], flown.alt_m[-1], marker="x", color=colors[name], markersize=9, markeredgewidth=2)
        # a terminated vehicle reports airspeed 0 from its expenditure on: its line stops at the last airspeed it flew
        states = [s for s in run.states.get(name, ()) if isinstance(s.get("airspeed_m_s"), (int, float))
                  and (end is None or s["time_s"] <= end) and s.get("terminated") is not True]
        if states:
            (line,) = ax_speed.plot([s["time_s"] for s in states], [s["airspeed_m_s"] for s in states], color=colors[name],
                                    label=name, linewidth=1.2)
            line.set_gid(f"speed:{name}")
    ax_alt.set_ylabel("altitude AMSL, m")
    ax_speed.set_ylabel("airspeed, m/s")
    ax_speed.set_xlabel("mission time, s")
    ax_alt.set_title("Altitude (AMSL) and airspeed; x: expended or lost")
    for ax in (ax_alt, ax_speed):
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7, loc="best", ncol=2)
    fig.tight_layout()
    return fig


def _draw(fig: Figure, path: Path) -> None:
    try:
        _save(fig, path)
    finally:
        plt.close(fig)


def plot_run(run: RunLog, out_dir: str | os.PathLike[str], report: Report | None = None) -> Plots:
    """Write map.png, gantt.png and altitude_airspeed.png into `out_dir` (created if need be)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: expected a directory for the PNG files, found a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot create the directory: {exc.strerror or exc}") from None
    for name in (MAP_PNG, GANTT_PNG, PROFILE_PNG):
        check_output(out / name, run.info.path)
    report = report if report is not None else build_report(run)
    events = events_of(run)
    fig, extent = map_figure(run, report, events)
    _draw(fig, out / MAP_PNG)
    _draw(gantt_figure(run, report, events), out / GANTT_PNG)
    _draw(profile_figure(run, events), out / PROFILE_PNG)
    return Plots(out / MAP_PNG, out / GANTT_PNG, out / PROFILE_PNG, extent)


@dataclass(frozen=True)
class TaskCoverage:
    """One task ("<target> <task>") over a batch's completed runs: how many flew it, did it, did it inside [l, u]."""

    task: str
    runs: int
    executed: int
    inside: int


def batch_figure(executed_s: list[float], planned_fuzzy_s: list[tuple[float, float, float]],
                 coverage: list[TaskCoverage], completed: int, total: int) -> Figure:
    """The Figure of a Monte-Carlo batch's summary.png: the completed runs' executed makespans (a histogram with
    edged bars) against the planned makespan triangle(s) (a filled, thick curve on its own axis; the mean of the
    memberships when the runs planned differently), and each task's window coverage; legends below the axes."""

    def membership(x: np.ndarray, tri: tuple[float, float, float]) -> np.ndarray:
        lo, mid, hi = tri
        up = np.where(mid > lo, (x - lo) / max(mid - lo, 1e-9), (x >= mid).astype(float))
        down = np.where(hi > mid, (hi - x) / max(hi - mid, 1e-9), (x <= mid).astype(float))
        return np.clip(np.minimum(up, down), 0.0, 1.0)

    fig = Figure(figsize=(12, 5.2))  # not pyplot's: nothing to close once written
    ax1, ax2 = fig.subplots(1, 2)
    executed, tris = list(executed_s), list(planned_fuzzy_s)
    lo = min(executed + [t[0] for t in tris], default=0.0)
    hi = max(executed + [t[2] for t in tris], default=1.0)
    pad = max(1.0, 0.05 * (hi - lo))
    handles = []
    if executed:
        *_, patches = ax1.hist(executed, bins=max(10, min(40, len(executed))), range=(lo - pad, hi + pad), color="tab:blue",
                               alpha=0.75, edgecolor="black", linewidth=0.7, label=f"executed ({len(executed)} runs)")
        handles.append(patches[0] if hasattr(patches, "__getitem__") else patches)
        ax1.set_ylim(0.0, 1.3 * ax1.get_ylim()[1])  # headroom: the bars stay below the triangle's l, m, u labels
    ax1.set_xlabel("makespan (mission s)")
    ax1.set_ylabel("runs")
    if tris:
        twin = ax1.twinx()
        x = np.linspace(lo - pad, hi + pad, 400)
        same = len(set(tris)) == 1
        y = membership(x, tris[0]) if same else np.mean([membership(x, t) for t in tris], axis=0)
        label = "planned triangle" if same else f"planned triangles (mean of {len(tris)})"
        twin.fill_between(x, y, color="tab:red", alpha=0.12, linewidth=0)
        (curve,) = twin.plot(x, y, color="tab:red", linewidth=2.4, label=label)
        handles.append(curve)
        if same:
            for v, name in zip(tris[0], ("l", "m", "u")):
                twin.axvline(v, color="tab:red", linestyle=":", linewidth=1.0)
                twin.text(v, 1.12, name, color="tab:red", ha="center", fontsize=9)
        twin.set_ylim(0.0, 1.2)
        twin.set_ylabel("membership of the planned makespan")
    if handles:
        ax1.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    ax1.set_title("executed makespan against the planned triangle", pad=18)
    if coverage:
        xs = np.arange(len(coverage))
        ax2.bar(xs - 0.2, [c.executed / c.runs for c in coverage], width=0.4, color="tab:gray", edgecolor="black",
                linewidth=0.6, label="executed")
        ax2.bar(xs + 0.2, [c.inside / c.runs for c in coverage], width=0.4, color="tab:green", edgecolor="black",
                linewidth=0.6, label="inside [l, u]")
        ax2.set_xticks(xs, [c.task for c in coverage], rotation=45, ha="right")
        ax2.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False)
    ax2.set_ylim(0.0, 1.05)
    ax2.set_ylabel("fraction of completed runs")
    ax2.set_title("coverage of the fuzzy windows per task", pad=24)
    fig.suptitle(f"{completed} of {total} runs completed")
    fig.tight_layout()
    return fig
