"""What happened to each vehicle of a recorded run, as the pictures and the HTML report draw it: losses,
expenditures, holds, replans, the sink, and positions in km east/north of a reference."""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynamics.geodesy import MEAN_EARTH_RADIUS_M
from logs.reader import RunLog, Track, open_log
from logs.topics import TASK_ORDER
from logs.topics import vehicle_colors  # noqa: F401 - the pictures' and the report's colours
from logs.report import Report

# the /log line mission/run.py writes when a vehicle is lost ("uav2 lost: scenario event at 60 s")
_LOST = re.compile(r"^(?P<vehicle>\S+) lost\b")


@dataclass(frozen=True)
class Hold:
    """A vehicle held (loitering for a predecessor) from `start_s` to `end_s`, mission seconds."""

    vehicle: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Replan:
    """Plan revision `revision` (>= 1), recorded at mission time `time_s`, and why."""

    revision: int
    time_s: float
    reason: str


@dataclass(frozen=True)
class MapFrame:
    """Kilometres east and north of a reference point (an equirectangular projection at its latitude)."""

    ref_lat_deg: float
    ref_lon_deg: float
    ref_name: str

    def km(self, lat_deg: Any, lon_deg: Any) -> tuple[np.ndarray, np.ndarray]:
        """(east_km, north_km) of the points."""
        lat = np.asarray(lat_deg, dtype=float)
        lon = np.asarray(lon_deg, dtype=float)
        east = np.radians(lon - self.ref_lon_deg) * math.cos(math.radians(self.ref_lat_deg)) * MEAN_EARTH_RADIUS_M / 1000.0
        north = np.radians(lat - self.ref_lat_deg) * MEAN_EARTH_RADIUS_M / 1000.0
        return east, north

    def degrees(self, east_km: Any, north_km: Any) -> tuple[np.ndarray, np.ndarray]:
        """(lat_deg, lon_deg) of points given in km east/north (the inverse of `km`)."""
        north = np.asarray(north_km, dtype=float) * 1000.0 / MEAN_EARTH_RADIUS_M
        east = np.asarray(east_km, dtype=float) * 1000.0 / (MEAN_EARTH_RADIUS_M * math.cos(math.radians(self.ref_lat_deg)))
        return self.ref_lat_deg + np.degrees(north), self.ref_lon_deg + np.degrees(east)


@dataclass(frozen=True)
class RunEvents:
    """Per vehicle: when it was lost or expended, its holds; the replans; the sink (lat, lon) if the scenario had one."""

    lost_s: dict[str, float]
    expended_s: dict[str, float]
    holds: tuple[Hold, ...]
    replans: tuple[Replan, ...]
    sink: tuple[float, float] | None

    def end_s(self, vehicle: str) -> float | None:
        """When the vehicle stopped flying its mission (lost or expended), None if it flew to the end."""
        ends = [t for t in (self.lost_s.get(vehicle), self.expended_s.get(vehicle)) if t is not None]
        return min(ends) if ends else None


def _sink(attachments: list[tuple[str, str, bytes]]) -> tuple[float, float] | None:
    # the scenario the run recorded (its TOML attachment) says where the sink is; nothing else does
    for _name, media_type, data in attachments:
        if media_type != "application/toml":
            continue
        try:
            sink = tomllib.loads(data.decode("utf-8")).get("tasks", {}).get("sink")
        except (UnicodeDecodeError, tomllib.TOMLDecodeError, AttributeError):
            return None
        if isinstance(sink, dict) and all(isinstance(sink.get(k), (int, float)) for k in ("lat_deg", "lon_deg")):
            return float(sink["lat_deg"]), float(sink["lon_deg"])
    return None


def run_events(run: RunLog, attachments: list[tuple[str, str, bytes]] | None = None) -> RunEvents:
    """The events of `run`; `attachments` (name, media type, bytes) give the scenario's sink."""
    lost: dict[str, float] = {}
    for line in run.logs:
        m = _LOST.match(str(line.get("message", "")))
        if m and isinstance(line.get("time_s"), (int, float)):
            lost.setdefault(m.group("vehicle"), float(line["time_s"]))
    expended: dict[str, float] = {}
    holds: list[Hold] = []
    for vehicle, states in run.states.items():
        start = None
        for s in states:
            t = s.get("time_s")
            if not isinstance(t, (int, float)):
                continue
            if s.get("terminated") is True and vehicle not in expended:
                expended[vehicle] = float(t)
            if s.get("holding") is True and start is None:
                start = float(t)
            elif s.get("holding") is not True and start is not None:
                holds.append(Hold(vehicle, start, float(t)))
                start = None
        if start is not None:
            holds.append(Hold(vehicle, start, float(states[-1]["time_s"])))
    replans = tuple(Replan(int(p["revision"]), float(p["time_s"]), str(p.get("reason", "")).removeprefix("replan: "))
                    for p in run.plans if int(p.get("revision", 0)) >= 1)
    return RunEvents(lost, expended, tuple(holds), replans, _sink(attachments or []))


def local_frame(run: RunLog, targets: dict[str, tuple[float, float]]) -> MapFrame:
    """The map's reference: the first target (by name), else the first vehicle's first fix, else 0, 0."""
    if targets:
        name = sorted(targets)[0]
        lat, lon = targets[name]
        return MapFrame(lat, lon, name)
    for name in sorted(run.tracks):
        track = run.tracks[name]
        if track.time_s:
            return MapFrame(track.lat_deg[0], track.lon_deg[0], f"{name}'s start")
    return MapFrame(0.0, 0.0, "0 N 0 E")


def position_at(track: Track, time_s: float) -> tuple[float, float, float]:
    """(lat, lon, alt) of a track at `time_s`, interpolated (held at its ends)."""
    return (float(np.interp(time_s, track.time_s, track.lat_deg)), float(np.interp(time_s, track.time_s, track.lon_deg)),
            float(np.interp(time_s, track.time_s, track.alt_m)))


def until(track: Track, end_s: float | None) -> Track:
    """The track's fixes up to `end_s` (all of them for None): a vehicle's line stops where it was expended or lost."""
    if end_s is None:
        return track
    n = int(np.searchsorted(np.asarray(track.time_s), end_s, side="right"))
    n = max(n, min(1, len(track.time_s)))
    return Track(track.time_s[:n], track.lat_deg[:n], track.lon_deg[:n], track.alt_m[:n])


def planned_routes(run: RunLog) -> tuple[list[tuple[int, dict[str, np.ndarray]]], dict[str, tuple[float, float]]]:
    """[(plan revision, vehicle -> (k, 2) array of (lon, lat))] of every /routes message; target -> (lat, lon).

    The k-th /routes message is the route of the k-th plan (mission/run.py records them together)."""
    revisions = [int(p.get("revision", k)) for k, p in enumerate(run.plans)]
    out: list[tuple[int, dict[str, np.ndarray]]] = []
    targets: dict[str, tuple[float, float]] = {}
    for k, collection in enumerate(run.routes):
        tracks: dict[str, np.ndarray] = {}
        for feature in collection.get("features", []):
            geometry = feature.get("geometry") or {}
            properties = feature.get("properties") or {}
            if geometry.get("type") == "LineString" and "vehicle" in properties:
                tracks[properties["vehicle"]] = np.asarray(geometry.get("coordinates", []), dtype=float).reshape(-1, 2)
            elif geometry.get("type") == "Point" and "target" in properties:
                lon, lat = geometry["coordinates"][:2]
                targets[properties["target"]] = (float(lat), float(lon))
        out.append((revisions[k] if k < len(revisions) else k, tracks))
    return out, targets


def task_points(run: RunLog, report: Report) -> list[tuple[str, str, str, float, float]]:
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
        lat, lon, _ = position_at(track, row.executed_s)
        points.append((row.target, row.task, vehicle, lat, lon))
    return points


@dataclass(frozen=True)
class PrecedenceLink:
    """One task of a target flown by one vehicle and its successor flown by another: the arrow the lanes draw."""

    target: str
    task: str
    time_s: float
    vehicle: str
    next_task: str
    next_time_s: float
    next_vehicle: str


def precedence_links(report: Report) -> list[PrecedenceLink]:
    """Between executed tasks of each target, in classify → attack → verify order, the links from one vehicle to
    another (one vehicle's own order needs none), targets in name order."""
    executed = {(r.target, r.task): (r.executed_s, r.executed_by or r.vehicle) for r in report.tasks if r.executed_s is not None}
    links = []
    for target in sorted({t for t, _ in executed}):
        chain = [(task, *executed[(target, task)]) for task in TASK_ORDER if (target, task) in executed]
        for (task_a, ta, va), (task_b, tb, vb) in zip(chain, chain[1:]):
            if va != vb:
                links.append(PrecedenceLink(target, task_a, ta, va, task_b, tb, vb))
    return links


def lane_spans(run: RunLog, report: Report, events: RunEvents, vehicle: str) -> list[tuple[str, float, float]]:
    """(kind, start_s, end_s) of a vehicle's lane: transit, then (a sink vehicle) its loiter in the sink; holds apart."""
    track = run.tracks.get(vehicle)
    if track is None or not track.time_s:
        return []
    start, last = float(track.time_s[0]), float(track.time_s[-1])
    end = events.end_s(vehicle)
    if end is not None:
        return [("transit", start, end)]
    done = [r.executed_s for r in report.tasks if (r.executed_by or r.vehicle) == vehicle and r.executed_s is not None]
    loiter_from = max(done, default=start)
    if events.sink is not None:
        # in the sink from the first fix within 1.5 km of it after the last task
        frame = MapFrame(events.sink[0], events.sink[1], "sink")
        x, y = frame.km(track.lat_deg, track.lon_deg)
        near = np.nonzero((np.hypot(x, y) < 1.5) & (np.asarray(track.time_s) >= loiter_from))[0]
        loiter_from = float(track.time_s[near[0]]) if len(near) else last
    return [("transit", start, loiter_from), ("loiter", loiter_from, last)] if loiter_from < last else [("transit", start, last)]


def events_of(run: RunLog) -> RunEvents:
    """The run's events, with the sink from the scenario the log carries (read from its file)."""
    try:
        attachments = [(a.name, a.media_type, a.data) for a in open_log(run.info.path).attachments()]
    except Exception:  # noqa: BLE001 - a log without readable attachments still draws, without its sink
        attachments = []
    return run_events(run, attachments)
