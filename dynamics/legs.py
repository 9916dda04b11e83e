"""A leg of a flight-time table, the path it flies and its time by the characterised model (no JSBSim)."""

from __future__ import annotations

import functools
import random
from dataclasses import dataclass
from typing import Sequence

from dynamics import dubins
from dynamics.geodesy import GeoPoint, LocalFrame, direct
from dynamics.task_geometry import LegPath, LegPerformance, Task, leg_path


@dataclass(frozen=True)
class Leg:
    """One timed flight: from `start` (alt = start altitude) with `heading_deg` to the task at `target`.

    target.alt_m is the task altitude; loop_back marks the turnaround (start where the classify of the
    same target was accepted, `task_geometry.accepted_at`);
    wind/turbulence are this draw's; seed seeds the turbulence.
    """

    aircraft: str
    start: GeoPoint
    heading_deg: float
    target: GeoPoint
    task: Task
    loop_back: bool = False
    wind_speed_m_s: float = 0.0
    wind_from_deg: float = 0.0
    turbulence: str = "none"
    seed: int = 0


@dataclass(frozen=True)
class LegTime:
    """The outcome of a leg: time_s, the heading (nose) on arrival, how many passes over the target
    it took (2: too short for the altitude change, came back) and the path words flown."""

    time_s: float
    arrival_heading_deg: float
    passes: int
    words: str


def wrap_deg(a: float) -> float:
    """`a` in degrees wrapped to [-180, 180)."""
    return (a + 180.0) % 360.0 - 180.0


@functools.lru_cache(maxsize=65536)
def _offset_m(target_lat: float, target_lon: float, lat: float, lon: float) -> tuple[float, float]:
    """(east_m, north_m) of a point in the target's local frame (cached: a table's legs share them)."""
    return LocalFrame(GeoPoint(target_lat, target_lon)).to_enu_deg(lat, lon)


def leg_pose(leg: Leg) -> tuple[dubins.Pose, float, float]:
    """The leg's start pose in the target-centred frame and the wind (east, north) in m/s."""
    e, n = _offset_m(leg.target.lat_deg, leg.target.lon_deg, leg.start.lat_deg, leg.start.lon_deg)
    we, wn = dubins.wind_vector_m_s(leg.wind_speed_m_s, leg.wind_from_deg)
    return dubins.Pose(e, n, leg.heading_deg % 360.0), we, wn


def plan_leg(leg: Leg, perf: LegPerformance) -> LegPath:
    """The waypoints a leg flies with `perf` (`leg_performance(leg.aircraft, leg.turbulence)` for the table's)
    and their model times (`dynamics.task_geometry.leg_path`; both methods fly this plan)."""
    pose, we, wn = leg_pose(leg)
    return leg_path(pose, leg.start.alt_m, leg.target.alt_m, perf, we, wn, turnaround=leg.loop_back)


def model_leg_time(leg: Leg, perf: LegPerformance) -> LegTime:
    """Time a leg with the characterised performance `perf` and Dubins paths in wind (no JSBSim)."""
    path = plan_leg(leg, perf)
    return LegTime(path.time_s, path.end.heading_deg, path.passes, "+".join(p.words for p in path.points))


def random_legs(aircraft: Sequence[str], count: int, seed: int, *, wind_max_m_s: float = 10.0, turbulence: str = "none") -> list[Leg]:
    """`count` seeded random legs like those of tables, cycling through `aircraft`: classify/verify
    passes 1.5-6 km away with -60..+60 m of height change, attacks with 150-250 m of descent, and
    one in six a turnaround (170-230 m down); any heading, wind 0..wind_max_m_s from anywhere."""
    rng = random.Random(f"random-legs:{seed}")
    legs = []
    for k in range(count):
        ac = aircraft[k % len(aircraft)]
        start = GeoPoint(47.0 + rng.uniform(-0.05, 0.05), 8.0 + rng.uniform(-0.05, 0.05), rng.uniform(600.0, 900.0))
        loop = rng.random() < 1.0 / 6.0
        task = Task.ATTACK if loop else rng.choice(list(Task))
        if loop:
            target, dh = start, -rng.uniform(170.0, 230.0)
        else:
            target = direct(start, rng.uniform(0.0, 360.0), rng.uniform(1500.0, 6000.0))
            dh = -rng.uniform(150.0, 250.0) if task is Task.ATTACK else rng.uniform(-60.0, 60.0)
        legs.append(
            Leg(ac, start, rng.uniform(0.0, 360.0), target.with_alt(start.alt_m + dh), task, loop,
                rng.uniform(0.0, wind_max_m_s), rng.uniform(0.0, 360.0), turbulence, rng.randrange(2**31))
        )
    return legs
