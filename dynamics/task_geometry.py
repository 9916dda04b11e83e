"""The one flight geometry of a task: its altitude, its acceptance rule, and the paths flown to it.

Every module that needs to know where and how a task is flown reads it here: the flight-time
model times these paths, `mission.items` emits them as waypoints, the dispatcher and the report
judge a task by this acceptance rule. No other module reads the `*_agl_m` or `altitude_step_m`
keys, places a turnaround or detour point, or tests acceptance.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from dynamics.geodesy import GeoPoint


class Task(enum.Enum):
    """The three tasks on every target, in their order (FORMULATION.md)."""

    CLASSIFY = "classify"
    ATTACK = "attack"
    VERIFY = "verify"


#: Horizontal acceptance radius of a task waypoint: the task is done when the aircraft comes this
#: close to the point (ArduPilot's rule; `avops vehicle` follows it), or crosses the line through
#: it square to the leg.
ACCEPTANCE_RADIUS_M = 50.0

#: Vertical tolerance of a task pass per turbulence intensity: within this of the task altitude the
#: task counts as flown at its height. In calm air the guidance holds height within a few metres;
#: with turbulence its altitude hold wanders (J3Cub, the worst: sd 10 m and peaks of 30 m in light,
#: sd 35 m and peaks of 80 m in moderate), and a pass the plan put at the right height is not flown
#: again for a gust.
ALT_TOLERANCE_M = {"none": 15.0, "light": 40.0, "moderate": 100.0}


def alt_tolerance_m(turbulence: str) -> float:
    """The vertical tolerance of a task pass in this turbulence ('none', 'light', 'moderate')."""
    return ALT_TOLERANCE_M[getattr(turbulence, "value", turbulence)]


@dataclass(frozen=True)
class TaskHeights:
    """Task heights above the target (metres) and the per-vehicle altitude step."""

    classify_agl_m: float = 200.0
    attack_agl_m: float = 30.0
    verify_agl_m: float = 200.0
    altitude_step_m: float = 30.0

    def agl_m(self, task: Task) -> float:
        """Height of `task` above its target, metres."""
        return {Task.CLASSIFY: self.classify_agl_m, Task.ATTACK: self.attack_agl_m, Task.VERIFY: self.verify_agl_m}[task]

    def alt_m(self, target: GeoPoint, task: Task, slot: int) -> float:
        """Altitude MSL at which the vehicle in altitude slot `slot` (1-based) does `task` over `target`."""
        return target.alt_m + self.agl_m(task) + (slot - 1) * self.altitude_step_m


@dataclass(frozen=True)
class Acceptance:
    """When a task counts as flown: horizontally within `radius_m` of its point, vertically within
    `alt_tolerance_m` of `alt_m` (AMSL)."""

    alt_m: float
    radius_m: float
    alt_tolerance_m: float

    def inside_height(self, executed_alt_m: float) -> bool:
        """True when an altitude (AMSL) is within the vertical tolerance of the task altitude."""
        return math.isfinite(executed_alt_m) and abs(executed_alt_m - self.alt_m) <= self.alt_tolerance_m


def takeoff_alt_m(home_alt_m: float, takeoff_agl_m: float, first_alt_m: float) -> float:
    """Altitude (AMSL) a vehicle on the ground climbs to in its takeoff: `takeoff_agl_m` above its
    home, or the altitude of the mission's first location item after the takeoff if that is higher
    (clear of the ground first, and no descent right after the takeoff)."""
    return max(home_alt_m + takeoff_agl_m, first_alt_m)
