"""Synthetic but realistic run data (a fleet flying a classify/attack/verify plan) for tests, benchmarks and demos."""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass, field
from typing import Any

from logs import topics
from planner.plan import FleetPlan, Plan
from planner.problem import Problem
from planner.vocabulary import Task

_M_PER_DEG_LAT = 111_320.0
_TASK_S = 0.5  # from a task's start event to its done event; the executive holds the start
# MAVLink traffic per vehicle (messages per second of mission time, payload bytes, direction) at the
# rates `avops vehicle` streams by default (4 Hz fast streams, 1 Hz slow ones), plus the GCS heartbeat.
MAVLINK_STREAMS: tuple[tuple[str, float, int, str], ...] = (
    ("HEARTBEAT", 1.0, 9, "rx"),
    ("SYSTEM_TIME", 1.0, 12, "rx"),
    ("GPS_RAW_INT", 1.0, 52, "rx"),
    ("SYS_STATUS", 4.0, 43, "rx"),
    ("GLOBAL_POSITION_INT", 4.0, 28, "rx"),
    ("ATTITUDE", 4.0, 28, "rx"),
    ("VFR_HUD", 4.0, 20, "rx"),
    ("MISSION_CURRENT", 4.0, 18, "rx"),
    ("HEARTBEAT", 1.0, 9, "tx"),
)


@dataclass(frozen=True)
class Call:
    """One recorder call at mission time `time_s`: Recorder.<method>(*args, **kwargs)."""

    time_s: float
    method: str
    args: tuple[Any, ...]
    kwargs: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ExpectedTask:
    """What the report must find for one task (mission seconds)."""

    target: str
    task: str
    vehicle: str
    planned_time_s: float
    planned_s: tuple[float, float, float]
    executed_s: float


@dataclass(frozen=True)
class SyntheticRun:
    """A whole run as recorder calls in time order, with the plan, table and expected report rows."""

    start_unix_s: float
    vehicles: tuple[str, ...]
    targets: dict[str, tuple[float, float]]
    table: Problem
    plan: FleetPlan
    routes: dict[str, Any]
    calls: tuple[Call, ...]
    expected: tuple[ExpectedTask, ...]
    duration_s: float

    def replay(self, recorder: Any, *, speedup: float | None = None, until_s: float | None = None) -> int:
        """Feed the calls into `recorder`; paced at `speedup` x real time when given. Returns calls made."""
        wall0 = time.perf_counter()
        count = 0
        for call in self.calls:
            if until_s is not None and call.time_s > until_s:
                break
            if speedup is not None:
                delay = wall0 + call.time_s / speedup - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            getattr(recorder, call.method)(*call.args, **call.kwargs)
            count += 1
        return count


def _to_latlon(origin: tuple[float, float], east_m: float, north_m: float) -> tuple[float, float]:
    lat0, lon0 = origin
    return (lat0 + north_m / _M_PER_DEG_LAT, lon0 + east_m / (_M_PER_DEG_LAT * math.cos(math.radians(lat0))))


def make_run(
    n_vehicles: int = 3,
    n_targets: int = 2,
    *,
    seed: int = 0,
    rate_hz: float = 4.0,
    mavlink: bool = True,
    mavlink_rate_scale: float = 1.0,
    airspeed_m_s: float = 22.0,
    separation_s: float = 5.0,
    turnaround_s: float = 40.0,
    sink_s: float = 30.0,
    start_unix_s: float | None = None,
    origin: tuple[float, float] = (47.397742, 8.545594),
) -> SyntheticRun:
    """A fleet of `n_vehicles` (uav1..) doing classify/attack/verify on `n_targets` (t1..).

    Vehicle k <= n_targets classifies then attacks target k (expended); the others verify
    targets in turn and end in the sink. Executed times deviate from planned ones by ~1 %
    (wind); fixes and states come at `rate_hz`, MAVLink at MAVLINK_STREAMS' rates
    times `mavlink_rate_scale`.
    """
    if n_vehicles <= n_targets:
        raise ValueError(f"n_vehicles: expected more vehicles than targets ({n_targets}), found {n_vehicles}")
    rng = random.Random(seed)
    vehicles = tuple(f"uav{k + 1}" for k in range(n_vehicles))
    targets_xy = {f"t{j + 1}": (rng.uniform(-4000, 4000), rng.uniform(2500, 6000)) for j in range(n_targets)}
    bases = {v: (200.0 * (k - n_vehicles / 2), 0.0) for k, v in enumerate(vehicles)}
    verifiers = vehicles[n_targets:]

    def flight_s(a: tuple[float, float], b: tuple[float, float]) -> float:
        return math.dist(a, b) / airspeed_m_s

    # planned schedule: route[vehicle] = [(target, task, time_s)], with precedence and separation
    routes: dict[str, list[tuple[str, str, float]]] = {v: [] for v in vehicles}
    attack_time: dict[str, float] = {}
    for j, (target, xy) in enumerate(targets_xy.items()):
        attacker = vehicles[j]
        classify = flight_s(bases[attacker], xy)
        attack = classify + max(turnaround_s, separation_s)
        routes[attacker] += [(target, "classify", classify), (target, "attack", attack)]
        attack_time[target] = attack
    position = dict(bases)
    clock = {v: 0.0 for v in verifiers}
    for j, (target, xy) in enumerate(targets_xy.items()):
        verifier = verifiers[j % len(verifiers)]
        arrive = clock[verifier] + flight_s(position[verifier], xy)
        verify = max(arrive, attack_time[target] + separation_s)
        routes[verifier].append((target, "verify", verify))
        clock[verifier], position[verifier] = verify, xy

    vehicle_no = {v: k + 1 for k, v in enumerate(vehicles)}
    target_no = {t: j + 1 for j, t in enumerate(targets_xy)}

    def triangle(m: float) -> tuple[float, float, float]:
        return (round(0.97 * m, 3), round(m, 3), round(1.05 * m, 3))

    plan_tasks, plan_routes, expected = [], [], []
    sink_xy = (0.0, -1500.0)
    for v in vehicles:
        visits = []
        for target, task, t in routes[v]:
            plan_tasks.append({"target": target_no[target], "task": task, "vehicle": vehicle_no[v], "time": round(t, 3), "time_fuzzy": list(triangle(t))})
            visits.append({"target": target_no[target], "task": task, "time": round(t, 3)})
        end = "attack" if routes[v] and routes[v][-1][1] == "attack" else "sink"
        plan_routes.append({"vehicle": vehicle_no[v], "visits": visits, "end": end})
    plan_tasks.sort(key=lambda x: (x["time"], x["target"]))
    makespan = max(x["time"] for x in plan_tasks)
    plan = FleetPlan(Plan.from_dict({
        "status": "optimal",
        "objective": round(makespan + 0.1 * sum(x["time"] for x in plan_tasks), 3),
        "makespan": makespan,
        "tasks": plan_tasks,
        "departures": [{"vehicle": vehicle_no[v], "delay": 0.0} for v in vehicles],
        "routes": plan_routes,
        "model": {"formulation": "paper", "binary": 0, "continuous": 0, "equality": 0, "inequality": 0},
        "solver": {"name": "cbc", "seconds": 0.05, "gap": 0.0},
    }), tuple(vehicles), tuple(targets_xy))
    n_rows = n_targets + n_vehicles
    table = Problem.from_table({
        "targets": n_targets,
        "vehicles": n_vehicles,
        "separation": separation_s,
        "task_weight": 0.1,
        "flight_time": [[round(flight_s((list(targets_xy.values()) + list(bases.values()))[i], xy), 3) for xy in targets_xy.values()] for i in range(n_rows)],
        "meta": {"vehicle_names": list(vehicles), "target_names": list(targets_xy)},
    }, "synthetic run's table")

    # executed: each leg takes 1 % +- 1 % longer or shorter (wind); the executive holds verifiers
    # until the attack plus the separation, so precedence holds whatever the wind did
    executed: dict[tuple[str, str], float] = {}
    waypoints: dict[str, list[tuple[float, tuple[float, float]]]] = {}
    pending = {v: list(routes[v]) for v in vehicles}
    attack_done: dict[str, float] = {}
    for v in vehicles:  # attackers first: their times do not depend on anyone
        if v in verifiers:
            continue
        points = [(0.0, bases[v])]
        for target, task, t in pending[v]:
            done = t * (1.0 + rng.gauss(0.0, 0.01))
            if task == "attack":
                done = max(done, executed[(target, "classify")] + separation_s + _TASK_S)
                attack_done[target] = done
            executed[(target, task)] = done
            points.append((done, targets_xy[target]))
        waypoints[v] = points
    for v in verifiers:
        points = [(0.0, bases[v])]
        for target, task, t in pending[v]:
            last_t, last_xy = points[-1]
            arrive = last_t + flight_s(last_xy, targets_xy[target]) * (1.0 + rng.gauss(0.0, 0.01))
            done = max(arrive, attack_done[target] + separation_s + _TASK_S)
            executed[(target, task)] = done
            points.append((done, targets_xy[target]))
        last_t, last_xy = points[-1]
        points.append((last_t + flight_s(last_xy, sink_xy), sink_xy))
        waypoints[v] = points
    duration_s = max(p[-1][0] for p in waypoints.values()) + sink_s

    for v in vehicles:
        for target, task, t in routes[v]:
            expected.append(ExpectedTask(target, task, v, round(t, 3), triangle(t), executed[(target, task)]))

    start = time.time() if start_unix_s is None else start_unix_s
    targets_ll = {name: _to_latlon(origin, *xy) for name, xy in targets_xy.items()}
    geo = topics.routes_geojson(
        {v: [_to_latlon(origin, *bases[v])] + [_to_latlon(origin, *targets_xy[t]) for t, _, _ in routes[v]] + ([] if v not in verifiers else [_to_latlon(origin, *sink_xy)]) for v in vehicles},
        targets_ll,
    )
    calls: list[Call] = [
        Call(0.0, "table", (table,), {"time_s": 0.0}),
        Call(0.0, "plan", (plan, 0.0, "initial"), {}),
        Call(0.0, "routes", (geo,), {"time_s": 0.0}),
        Call(0.0, "log", ("info", f"synthetic run: {n_vehicles} vehicles, {n_targets} targets", 0.0)),
    ]
    dt = 1.0 / rate_hz
    for v in vehicles:
        points = waypoints[v]
        expended_at = points[-1][0] if v not in verifiers else None
        end_s = expended_at if expended_at is not None else duration_s
        k = 0
        n = int(end_s / dt) + 1
        alt = 100.0 + 30.0 * vehicle_no[v]
        for i in range(n):
            t = i * dt
            while k + 1 < len(points) - 1 and points[k + 1][0] < t:
                k += 1
            (t0, a), (t1, b) = points[k], points[min(k + 1, len(points) - 1)]
            f = 0.0 if t1 <= t0 else min(1.0, max(0.0, (t - t0) / (t1 - t0)))
            east, north = a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])
            # a loiter circle while waiting between legs, so the track looks flown
            east += 60.0 * math.sin(0.02 * t + vehicle_no[v])
            lat, lon = _to_latlon(origin, east, north)
            heading = math.atan2(b[0] - a[0], b[1] - a[1]) % (2 * math.pi)
            speed = airspeed_m_s + rng.gauss(0.0, 0.5)
            calls.append(Call(t, "fix", (v, t, lat, lon, alt + rng.gauss(0.0, 1.0))))
            calls.append(Call(t, "state", (v, t, {
                "roll_rad": rng.gauss(0.0, 0.1), "pitch_rad": rng.gauss(0.02, 0.02), "yaw_rad": heading,
                "airspeed_m_s": speed, "groundspeed_m_s": speed + rng.gauss(0.0, 1.0), "climb_m_s": rng.gauss(0.0, 0.3),
                "alt_m": alt, "mode": "AUTO", "armed": True, "mission_item": k + 1, "fuel_fraction": max(0.0, 1.0 - t / 3600.0),
            })))
        if mavlink:
            for name, rate, length, direction in MAVLINK_STREAMS:
                rate *= mavlink_rate_scale
                m = int(end_s * rate) + 1
                for i in range(m):
                    t = i / rate + rng.uniform(0.0, 0.01)
                    raw = bytes([0xFD, length, 0, 0, i % 256, vehicle_no[v], 1, 0, 0, 0]) + rng.randbytes(length + 2)
                    fields = _fields(name, rng, t)
                    calls.append(Call(t, "mavlink", (v, t, direction, raw, name, fields)))
    for (target, task), t in executed.items():
        vehicle = next(v for v in vehicles if any(x[0] == target and x[1] == task for x in routes[v]))
        planned = next(x[2] for x in routes[vehicle] if x[0] == target and x[1] == task)
        event = dict(target=target, task=Task.from_label(task), vehicle=vehicle, planned_time_s=round(planned, 3),
                     planned_s=tuple(triangle(planned)), precedence_ok=True, separation_ok=True)
        start_t = max(0.0, t - _TASK_S)
        calls.append(Call(start_t, "task", (topics.TaskEvent(start_t, topics.TaskEventKind.START, **event),)))
        lat, lon = targets_ll[target]
        calls.append(Call(t, "task", (topics.TaskEvent(t, topics.TaskEventKind.DONE, executed_s=t, lat_deg=lat, lon_deg=lon, **event),)))
    calls.sort(key=lambda c: c.time_s)
    return SyntheticRun(start, vehicles, targets_ll, table, plan, geo, tuple(calls), tuple(expected), duration_s)


def _fields(name: str, rng: random.Random, t: float) -> dict[str, Any]:
    if name == "HEARTBEAT":
        return {"type": 1, "autopilot": 3, "base_mode": 217, "custom_mode": 10, "system_status": 4, "mavlink_version": 3}
    if name == "GLOBAL_POSITION_INT":
        return {"time_boot_ms": int(t * 1000), "lat": 473977420 + rng.randrange(10000), "lon": 85455940 + rng.randrange(10000),
                "alt": 488000, "relative_alt": 100000, "vx": rng.randrange(-2200, 2200), "vy": rng.randrange(-2200, 2200), "vz": 0, "hdg": rng.randrange(36000)}
    if name == "ATTITUDE":
        return {"time_boot_ms": int(t * 1000), "roll": rng.gauss(0, 0.1), "pitch": rng.gauss(0, 0.05), "yaw": rng.uniform(-3.1, 3.1),
                "rollspeed": rng.gauss(0, 0.01), "pitchspeed": rng.gauss(0, 0.01), "yawspeed": rng.gauss(0, 0.01)}
    if name == "VFR_HUD":
        return {"airspeed": rng.gauss(22, 0.5), "groundspeed": rng.gauss(22, 1), "heading": rng.randrange(360), "throttle": 55, "alt": 100.0, "climb": 0.0}
    if name == "SYS_STATUS":
        return {"onboard_control_sensors_present": 1399979055, "load": 250, "voltage_battery": 12600, "current_battery": 1200, "battery_remaining": 90, "drop_rate_comm": 0}
    if name == "GPS_RAW_INT":
        return {"time_usec": int(t * 1e6), "fix_type": 3, "lat": 473977420, "lon": 85455940, "alt": 488000, "eph": 121, "epv": 200, "vel": 2200, "cog": 9000, "satellites_visible": 10}
    if name == "SYSTEM_TIME":
        return {"time_unix_usec": int(1.797e15 + t * 1e6), "time_boot_ms": int(t * 1000)}
    if name == "MISSION_CURRENT":
        return {"seq": 3, "total": 8, "mission_state": 3, "mission_mode": 1}
    return {"nav_roll": 0.0, "nav_pitch": 0.0, "nav_bearing": 90, "target_bearing": 90, "wp_dist": 1200, "alt_error": 0.0, "aspd_error": 0.0, "xtrack_error": 0.0}
