"""A small recorded run made by hand for the picture and HTML-report tests: three vehicles, one target, a sink, a
loss at 60 s and a replan, a hold, an attacker expended, a vehicle that ends in the sink."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.plans import named_plan
from logs import topics
from logs.topics import TaskEvent
from logs.recorder import Recorder

START_UNIX_S = 1_797_000_000.0
TARGET = (47.0, 8.0)
SINK = (47.02, 8.0)
SCENARIO_TOML = f"""name = "tiny"
[tasks]
sink = {{lat_deg = {SINK[0]}, lon_deg = {SINK[1]}, alt_m = 700}}
"""
END_S = 300.0
LOST_S = 60.0
HOLD_S = (160.0, 180.0)
EXPENDED_S = 152.0


def _tri(m: float) -> list[float]:
    return [m - 8.0, m, m + 10.0]


def _plan(revision: int) -> dict:
    if revision == 0:  # a classifies, b attacks, c verifies
        tasks = [(1, "classify", 1, 100.0), (1, "attack", 2, 150.0), (1, "verify", 3, 200.0)]
        routes = [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 100.0}], "end": "sink"},
                  {"vehicle": 2, "visits": [{"target": 1, "task": "attack", "time": 150.0}], "end": "attack"},
                  {"vehicle": 3, "visits": [{"target": 1, "task": "verify", "time": 200.0}], "end": "sink"}]
    else:  # c lost: a verifies too
        tasks = [(1, "classify", 1, 100.0), (1, "attack", 2, 150.0), (1, "verify", 1, 200.0)]
        routes = [{"vehicle": 1, "visits": [{"target": 1, "task": "classify", "time": 100.0},
                                            {"target": 1, "task": "verify", "time": 200.0}], "end": "sink"},
                  {"vehicle": 2, "visits": [{"target": 1, "task": "attack", "time": 150.0}], "end": "attack"}]
    return {"status": "optimal", "objective": 200.0, "makespan": 200.0,
            "tasks": [{"target": j, "task": k, "vehicle": v, "time": t, "time_fuzzy": _tri(t)} for j, k, v, t in tasks],
            "departures": [], "routes": routes, "clock_s": 0.0}


def _path(time_s: np.ndarray, *points: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(lat, lon) at `time_s` along straight legs through (time, lat, lon) points."""
    ts, lats, lons = zip(*points)
    return np.interp(time_s, ts, lats), np.interp(time_s, ts, lons)


def _bend(start: tuple[float, float], end: tuple[float, float], points: int = 12) -> list[tuple[float, float]]:
    """A planned track from `start` to `end` that bows to one side (as the model's turns do), `points` points."""
    f = np.linspace(0.0, 1.0, points)
    bow = 0.2 * np.sin(np.pi * f)  # off the straight line by up to a fifth of its length
    dlat, dlon = end[0] - start[0], end[1] - start[1]
    return [(float(start[0] + k * dlat - b * dlon), float(start[1] + k * dlon + b * dlat)) for k, b in zip(f, bow)]


def record_run(path: Path) -> Path:
    """Write the run to `path` (an MCAP file) and return it."""
    t = np.arange(0.0, END_S + 0.5, 1.0)
    paths = {
        "a": _path(t, (0.0, 46.99, 7.98), (101.0, *TARGET), (205.0, *TARGET), (260.0, *SINK), (END_S, *SINK)),
        "b": _path(t, (0.0, 46.98, 8.01), (152.0, *TARGET), (END_S, *TARGET)),
        "c": _path(t, (0.0, 47.01, 7.97), (LOST_S, 47.005, 7.985), (END_S, 47.005, 7.985)),
    }
    with Recorder(path, START_UNIX_S) as rec:
        rec.attach("tiny.toml", SCENARIO_TOML, "application/toml")
        for revision, time_s, reason in ((0, 0.0, "initial plan"), (1, 61.0, "replan: c lost (scenario event)")):
            rec.plan(named_plan(_plan(revision), ["a", "b", "c"] if revision == 0 else ["a", "b"], ["t1"]), time_s, reason)
            start = {name: (float(lat[int(time_s)]), float(lon[int(time_s)])) for name, (lat, lon) in paths.items()}
            tracks = {"a": _bend(start["a"], TARGET), "b": _bend(start["b"], TARGET)}
            if revision == 0:
                tracks["c"] = _bend(start["c"], TARGET)
            rec.routes(topics.routes_geojson(tracks, {"t1": TARGET}), time_s)
        rec.log("warning", f"c lost: scenario event at {LOST_S:g} s", LOST_S)
        for name, (lat, lon) in paths.items():
            for k, time_s in enumerate(t):
                if name == "c" and time_s > LOST_S:
                    break
                rec.fix(name, float(time_s), float(lat[k]), float(lon[k]), 700.0 - 0.2 * time_s)
                terminated = name == "b" and time_s >= EXPENDED_S  # as avops vehicle reports it: airspeed 0 from then on
                rec.state(name, float(time_s), {"airspeed_m_s": 0.0 if terminated else 30.0, "alt_m": 700.0 - 0.2 * time_s, "mode": "AUTO",
                                                 "armed": True, "terminated": terminated,
                                                 "holding": name == "a" and HOLD_S[0] <= time_s < HOLD_S[1]})
        done = {"classify": ("a", 101.0), "attack": ("b", EXPENDED_S), "verify": ("a", 205.0)}
        for task, (vehicle, time_s) in done.items():
            planned = {"classify": 100.0, "attack": 150.0, "verify": 200.0}[task]
            rec.task(TaskEvent.from_json({"time_s": time_s, "event": "done", "target": "t1", "task": task, "vehicle": vehicle, "planned_time_s": planned,
                      "planned_s": _tri(planned), "executed_s": time_s, "precedence_ok": True, "separation_ok": True,
                      "lat_deg": TARGET[0], "lon_deg": TARGET[1], "alt_m": 650.0}))
        rec.task(TaskEvent.from_json({"time_s": HOLD_S[0], "event": "hold", "target": "t1", "task": "verify", "vehicle": "a", "planned_time_s": None,
                  "planned_s": None, "executed_s": None, "precedence_ok": None, "separation_ok": None, "note": "waiting"}))
    return path
