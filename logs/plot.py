"""Pictures of a recorded run with matplotlib (Agg): map of tracks, Gantt of task times, altitude and airspeed."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; never a window, whatever the environment says
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from logs.errors import OutputError  # noqa: E402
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


def _colors(names: list[str]) -> dict[str, object]:
    cmap = plt.get_cmap("tab10" if len(names) <= 10 else "tab20")
    return {name: cmap(i % cmap.N) for i, name in enumerate(names)}


def _planned_tracks(run: RunLog) -> tuple[dict[str, np.ndarray], dict[str, tuple[float, float]]]:
    """vehicle -> (k, 2) array of (lon, lat) from the latest /routes; target -> (lat, lon)."""
    tracks: dict[str, np.ndarray] = {}
    targets: dict[str, tuple[float, float]] = {}
    for collection in run.routes:
        for feature in collection.get("features", []):
            geometry = feature.get("geometry") or {}
            properties = feature.get("properties") or {}
            if geometry.get("type") == "LineString" and "vehicle" in properties:
                tracks[properties["vehicle"]] = np.asarray(geometry.get("coordinates", []), dtype=float).reshape(-1, 2)
            elif geometry.get("type") == "Point" and "target" in properties:
                lon, lat = geometry["coordinates"][:2]
                targets[properties["target"]] = (float(lat), float(lon))
    return tracks, targets


def _task_points(run: RunLog, report: Report) -> list[tuple[str, str, str, float, float]]:
    """(target, task, vehicle, lat, lon) of every executed task: its event's point, else the track at that time."""
    points = []
    located = {(e["target"], e["task"]): e for e in run.tasks if e["event"] == "done" and "lat_deg" in e and "lon_deg" in e}
    for row in report.tasks:
        if row.executed_s is None:
            continue
        vehicle = row.executed_by or row.vehicle
        event = located.get((row.target, row.task))
        if event is not None:
            points.append((row.target, row.task, vehicle, float(event["lat_deg"]), float(event["lon_deg"])))
            continue
        track = run.tracks.get(vehicle)
        if track is None:
            continue
        lat = float(np.interp(row.executed_s, track.time_s, track.lat_deg))
        lon = float(np.interp(row.executed_s, track.time_s, track.lon_deg))
        points.append((row.target, row.task, vehicle, lat, lon))
    return points


def plot_map(run: RunLog, report: Report, path: Path) -> MapExtent:
    """Planned (dashed) and flown (solid) tracks per vehicle, targets and task points; returns the axis limits."""
    vehicles = run.vehicles
    colors = _colors(vehicles)
    planned, targets = _planned_tracks(run)
    fig, ax = plt.subplots(figsize=(9, 8))
    lons: list[np.ndarray] = []
    lats: list[np.ndarray] = []
    for name in vehicles:
        color = colors[name]
        if name in planned and len(planned[name]):
            xy = planned[name]
            ax.plot(xy[:, 0], xy[:, 1], linestyle="--", linewidth=1.0, color=color, alpha=0.8, label=f"{name} planned")
            lons.append(xy[:, 0])
            lats.append(xy[:, 1])
        track = run.tracks.get(name)
        if track is not None:
            ax.plot(track.lon_deg, track.lat_deg, linewidth=1.6, color=color, label=f"{name} flown")
            ax.plot(track.lon_deg[0], track.lat_deg[0], marker=">", color=color, markersize=6)
            lons.append(np.asarray(track.lon_deg))
            lats.append(np.asarray(track.lat_deg))
    for name, (lat, lon) in targets.items():
        ax.plot(lon, lat, marker="X", color="black", markersize=10)
        ax.annotate(name, (lon, lat), textcoords="offset points", xytext=(6, 6), fontsize=9, weight="bold")
        lons.append(np.array([lon]))
        lats.append(np.array([lat]))
    for target, task, vehicle, lat, lon in _task_points(run, report):
        ax.plot(lon, lat, marker=_TASK_MARKERS.get(task, "*"), markerfacecolor="none", markeredgecolor=colors.get(vehicle, "black"), markersize=9, markeredgewidth=1.6)
        lons.append(np.array([lon]))
        lats.append(np.array([lat]))
    for task, marker in _TASK_MARKERS.items():
        ax.plot([], [], marker=marker, linestyle="none", markerfacecolor="none", markeredgecolor="gray", label=task)
    if lons:
        all_lon, all_lat = np.concatenate(lons), np.concatenate(lats)
        lon_min, lon_max = float(all_lon.min()), float(all_lon.max())
        lat_min, lat_max = float(all_lat.min()), float(all_lat.max())
    else:
        lon_min = lon_max = lat_min = lat_max = 0.0
    # equal metres on both axes: widen the narrower extent (never shrink one) and fix the limits;
    # the aspect is then kept by the axes box, so the limits stay exactly these
    aspect = 1.0 / max(math.cos(math.radians(0.5 * (lat_min + lat_max))), 1e-3)
    half_lon = max(0.55 * (lon_max - lon_min), 1e-4)
    half_lat = max(0.55 * (lat_max - lat_min), 1e-4)
    half_lon = max(half_lon, half_lat * aspect)
    half_lat = max(half_lat, half_lon / aspect)
    mid_lon, mid_lat = 0.5 * (lon_min + lon_max), 0.5 * (lat_min + lat_max)
    ax.set_xlim(mid_lon - half_lon, mid_lon + half_lon)
    ax.set_ylim(mid_lat - half_lat, mid_lat + half_lat)
    ax.set_aspect(aspect, adjustable="box")
    ax.set_xlabel("longitude, deg")
    ax.set_ylabel("latitude, deg")
    ax.set_title("Planned (dashed) and flown (solid) tracks, targets (X), task points")
    ax.grid(True, alpha=0.3)
    ax.ticklabel_format(useOffset=False)
    ax.legend(fontsize=7, loc="best", ncol=2)
    fig.tight_layout()
    fig.canvas.draw()
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    _save(fig, path)
    plt.close(fig)
    return MapExtent(float(x0), float(x1), float(y0), float(y1))


def plot_gantt(run: RunLog, report: Report, path: Path) -> None:
    """One row per task: planned fuzzy window (bar l..u, whiskers, tick at the planned time) and the executed time."""
    rows = list(report.tasks)
    colors = _colors(run.vehicles)
    fig, ax = plt.subplots(figsize=(10, max(3.0, 0.35 * len(rows) + 1.5)))
    for i, row in enumerate(rows):
        color = colors.get(row.vehicle, "gray")
        if row.planned_s is not None:
            l, m, u = row.planned_s
            ax.barh(i, max(u - l, 1e-9), left=l, height=0.5, color=color, alpha=0.35, edgecolor=color)
            ax.errorbar([m], [i], xerr=[[m - l], [u - m]], fmt="|", color=color, capsize=4, markersize=12)
        if row.planned_time_s is not None:
            ax.plot(row.planned_time_s, i, marker="|", color="black", markersize=14)
        if row.executed_s is not None:
            ax.plot(row.executed_s, i, marker="D", color="black" if row.inside_window is not False else "red", markersize=6)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([f"{r.target} {r.task} ({r.vehicle})" for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("mission time, s")
    ax.set_title("Planned fuzzy windows [l, u] with planned time | and executed time \u25c6 (red: outside)")
    ax.grid(True, axis="x", alpha=0.3)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def plot_profile(run: RunLog, path: Path) -> None:
    """Altitude (from the fixes) and airspeed (from the states) of every vehicle against mission time."""
    vehicles = run.vehicles
    colors = _colors(vehicles)
    fig, (ax_alt, ax_speed) = plt.subplots(2, 1, sharex=True, figsize=(10, 7))
    for name in vehicles:
        track = run.tracks.get(name)
        if track is not None:
            ax_alt.plot(track.time_s, track.alt_m, color=colors[name], label=name, linewidth=1.2)
        states = [s for s in run.states.get(name, ()) if isinstance(s.get("airspeed_m_s"), (int, float))]
        if states:
            ax_speed.plot([s["time_s"] for s in states], [s["airspeed_m_s"] for s in states], color=colors[name], label=name, linewidth=1.2)
    ax_alt.set_ylabel("altitude, m")
    ax_speed.set_ylabel("airspeed, m/s")
    ax_speed.set_xlabel("mission time, s")
    ax_alt.set_title("Altitude and airspeed")
    for ax in (ax_alt, ax_speed):
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7, loc="best", ncol=2)
    fig.tight_layout()
    _save(fig, path)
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
    extent = plot_map(run, report, out / MAP_PNG)
    plot_gantt(run, report, out / GANTT_PNG)
    plot_profile(run, out / PROFILE_PNG)
    return Plots(out / MAP_PNG, out / GANTT_PNG, out / PROFILE_PNG, extent)
