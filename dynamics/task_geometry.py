"""The one flight geometry of a task: its altitude, its acceptance rule, and the paths flown to it.

Every module that needs to know where and how a task is flown reads it here: the flight-time
model times these paths, `mission.items` emits them as waypoints, the dispatcher and the report
judge a task by this acceptance rule. No other module reads the `*_agl_m` or `altitude_step_m`
keys, places a turnaround or detour point, or tests acceptance; `dynamics.in_flight` asks it what an
aircraft in flight has left (time to a point, the approach turn, holds, the track ahead).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace

from dynamics import dubins
from dynamics.errors import DynamicsInputError
from dynamics.geodesy import GeoPoint, LocalFrame
from planner.vocabulary import Task


#: Horizontal acceptance radius of a task waypoint: the task is done when the aircraft comes this
#: close to the point (ArduPilot's rule; `avops vehicle` follows it), or crosses the line through
#: it square to the leg.
ACCEPTANCE_RADIUS_M = 50.0

#: Vertical tolerance of a task pass per turbulence intensity: within this of the task altitude the
#: task counts as flown at its height. In calm air the guidance holds height within a few metres;
#: with turbulence its altitude hold wanders (J3Cub, the worst: sd 10 m and peaks of 30 m in light,
#: sd 35 m and peaks of 80 m in moderate, and up to 150 m at 1900 m MSL over 600 s, where its power no longer
#: outclimbs a long downdraft: README, Fidelity), and a pass the plan put at the right height is not flown
#: again for a gust. (So a low attack within the tolerance may be under the target: the report judges that too.)
ALT_TOLERANCE_M = {"none": 15.0, "light": 40.0, "moderate": 100.0}


def alt_tolerance_m(turbulence: str) -> float:
    """The vertical tolerance of a task pass in this turbulence ('none', 'light', 'moderate')."""
    return ALT_TOLERANCE_M[getattr(turbulence, "value", turbulence)]


@dataclass(frozen=True)
class TaskHeights:
    """Task heights above the target (metres), the per-vehicle altitude step, and the fleet's slots.

    Vehicle k (1-based slot) does a task `(k - 1) * altitude_step_m` above the task's band. Tasks of one
    height above the target share a band; a band lies at least `slots` steps above the band below it
    (raised there when the configured heights are closer), so that every slot of one band clears every
    other vehicle's slot of the next by a step: the attacker in the top slot and the verifier in the
    first are over one target seconds apart, and the report would see them at one height.
    """

    classify_agl_m: float = 200.0
    attack_agl_m: float = 30.0
    verify_agl_m: float = 200.0
    altitude_step_m: float = 30.0
    slots: int = 1

    @classmethod
    def of(cls, section: object, slots: int = 1) -> TaskHeights:
        """The heights of a scenario's [tasks] section (its pydantic model or a mapping) for a fleet of
        `slots` vehicles; defaults where absent."""
        values = {}
        for name in ("classify_agl_m", "attack_agl_m", "verify_agl_m", "altitude_step_m"):
            value = section.get(name) if isinstance(section, dict) else getattr(section, name, None)
            values[name] = float(value) if value is not None else getattr(cls, name)
        return cls(**values, slots=max(1, slots))

    def agl_m(self, task: Task) -> float:
        """Height of `task`'s band above its target (slot 1), metres."""
        return self._bands()[{Task.CLASSIFY: self.classify_agl_m, Task.ATTACK: self.attack_agl_m,
                              Task.VERIFY: self.verify_agl_m}[task]]

    def _bands(self) -> dict[float, float]:
        """Each configured height above the target -> its band's base, raised clear of the band below."""
        bands: dict[float, float] = {}
        below = None
        for agl in sorted({self.classify_agl_m, self.attack_agl_m, self.verify_agl_m}):
            # one vehicle cannot meet itself; with more, slot 1 of this band must clear the top slot of the last
            base = agl if below is None or self.slots == 1 else max(agl, below + self.slots * self.altitude_step_m)
            bands[agl] = below = base
        return bands

    def alt_m(self, target: GeoPoint, task: Task, slot: int) -> float:
        """Altitude MSL at which the vehicle in altitude slot `slot` (1-based) does `task` over `target`."""
        return target.alt_m + self.agl_m(task) + (slot - 1) * self.altitude_step_m

    def sink_alt_m(self, sink_alt_m: float, slot: int) -> float:
        """Altitude MSL of the sink loiter of the vehicle in altitude slot `slot` (1-based)."""
        return sink_alt_m + (slot - 1) * self.altitude_step_m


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


#: The plan aims this close to the task altitude, leaving the rest of the tolerance to the aircraft.
ALT_AIM_M = 5.0
#: A turn smaller than this is flown by the leg-following law alone (no roll-in lag modelled).
SMALL_TURN_DEG = 15.0
#: A wait shorter than this is left to the executive's pacing; a longer one is flown (detour, loop).
PACED_WAIT_S = 2.0
#: A flown wait aims to arrive this much before the planned time; the executive's pacing takes the rest.
WAIT_LEAD_S = 1.0
#: A left turn wins only when it is this much shorter than the right one: with the point about astern
#: (a loop's far point), the model and an aircraft a little off its pose then still turn the same way.
TURN_TIE_S = 3.0
#: A detour's via point lies at least this many turn radii from both ends of its leg.
DETOUR_CLEARANCE = 2.5
#: A height change's airspeed ratio this close to the level one is flown as level (calm air's: < 0.1 %; 1 s in 200 s).
SMALL_RATIO_CHANGE = 0.005


@dataclass(frozen=True)
class LegPerformance:
    """What a task flight needs of an aircraft: airspeed, turn, vertical rates, loiter radius.

    tas_m_s is the mean true airspeed flown at the cruise command; turn_rate_deg_s the rate at the
    guidance's bank limit (so the air-frame turn radius is tas / rate); turn_entry_lag_s the time lost
    rolling into the first turn; airspeed_ratio the mean airspeed made good per commanded airspeed
    (1 in calm air; in turbulence a power-limited aircraft makes less, one cruising near idle more);
    height_change_lag_s the time a height change begun from level flight loses before it goes at its
    rate (0 for avops's guidance, which commands the rate at once; an autopilot's energy controller ramps
    it in: ArduPlane's TECS and glide slope); climb_airspeed_ratio / sink_airspeed_ratio that of airspeed_ratio
    while climbing / descending (`changing_height`: an X8 descends 6 % faster than it cruises in light turbulence).
    """

    aircraft: str
    tas_m_s: float
    turn_rate_deg_s: float
    turn_entry_lag_s: float
    climb_rate_m_s: float
    sink_rate_m_s: float
    loiter_radius_m: float
    airspeed_ratio: float = 1.0
    height_change_lag_s: float = 0.0
    climb_airspeed_ratio: float = 1.0
    sink_airspeed_ratio: float = 1.0

    @property
    def command_tas_m_s(self) -> float:
        """The airspeed commanded to fly tas_m_s (the cruise command)."""
        return self.tas_m_s / self.airspeed_ratio

    @property
    def turn_radius_m(self) -> float:
        """Air-frame turn radius at the bank limit, metres."""
        return self.tas_m_s / math.radians(self.turn_rate_deg_s)

    def at_airspeed(self, command_tas_m_s: float) -> LegPerformance:
        """The same aircraft commanded `command_tas_m_s` (it flies airspeed_ratio times that): at the same bank
        limit the turn rate goes as 1 / airspeed (so the radius as airspeed squared); what a paced aircraft
        turns with."""
        tas_m_s = command_tas_m_s * self.airspeed_ratio
        if tas_m_s == self.tas_m_s:
            return self
        return replace(self, tas_m_s=tas_m_s, turn_rate_deg_s=self.turn_rate_deg_s * self.tas_m_s / tas_m_s)

    def paced(self, command_tas_m_s: float) -> LegPerformance:
        """The same aircraft paced to `command_tas_m_s`: slower than its cruise command it keeps its cruise turn
        radius (the autopilot banks less: `paced_bank_deg`), so pacing changes how fast it flies its path, not
        the path; faster, its bank limit widens the turn (`at_airspeed`). Turning tighter when slowed, a T-6 paced
        to its floor met points its plan timed the long way round turning the short way (50 s early, held,
        looped twice: generated seed 106) and left a point on a heading the next leg's plan did not foresee."""
        if command_tas_m_s * self.airspeed_ratio >= self.tas_m_s:
            return self.at_airspeed(command_tas_m_s)
        tas_m_s = command_tas_m_s * self.airspeed_ratio
        return replace(self, tas_m_s=tas_m_s, turn_rate_deg_s=self.turn_rate_deg_s * tas_m_s / self.tas_m_s)


    def changing_height(self, climb: bool, share: float) -> LegPerformance:
        """The aircraft over a flight that climbs (or descends) for `share` (0..1) of its time, at the same command:
        the airspeed it makes good there is its level one blended by that share with its climb (sink) one, the turn
        at the bank limit widening with it (`at_airspeed`)."""
        ratio = self.climb_airspeed_ratio if climb else self.sink_airspeed_ratio
        blended = self.airspeed_ratio + min(1.0, max(0.0, share)) * (ratio - self.airspeed_ratio)
        if blended == self.airspeed_ratio:
            return self
        return replace(self, airspeed_ratio=blended).at_airspeed(self.command_tas_m_s)


def paced_bank_deg(bank_limit_deg: float, tas_m_s: float, cruise_tas_m_s: float) -> float:
    """The bank that flies, at `tas_m_s`, the turn radius the bank limit flies at `cruise_tas_m_s` (the radius
    goes as airspeed squared over tan(bank)): the limit at cruise and above, less when slower
    (`LegPerformance.paced`)."""
    if tas_m_s >= cruise_tas_m_s or cruise_tas_m_s <= 0.0:
        return bank_limit_deg
    return math.degrees(math.atan(math.tan(math.radians(bank_limit_deg)) * (max(tas_m_s, 0.0) / cruise_tas_m_s) ** 2))


def altitude_time_s(perf: LegPerformance, start_alt_m: float, task_alt_m: float, climb_m_s: float = 0.0) -> float:
    """Time to come within ALT_AIM_M of the task altitude: the height-change lag, then the constant climb/sink
    rate. `climb_m_s`: the vertical speed now (up; 0: level, as a leg starts); a change already under way toward
    the task at half its rate or more has spent its lag."""
    dh = task_alt_m - start_alt_m
    if abs(dh) <= ALT_AIM_M:
        return 0.0
    rate = perf.climb_rate_m_s if dh > 0.0 else perf.sink_rate_m_s
    under_way = climb_m_s * math.copysign(1.0, dh) >= 0.5 * rate
    return (0.0 if under_way else perf.height_change_lag_s) + (abs(dh) - ALT_AIM_M) / rate


def over_height_change(perf: LegPerformance, start_alt_m: float, task_alt_m: float, level_time_s: Callable[[], float],
                       climb_m_s: float = 0.0) -> LegPerformance:
    """`perf` over a flight from `start_alt_m` to `task_alt_m` that takes `level_time_s()` at its level airspeed:
    `changing_height` for the share the height change takes (all, in a loop stretched to it); `perf` itself (not
    calling `level_time_s`) when the change's airspeed is the level one. `climb_m_s` as for `altitude_time_s`."""
    need_s = altitude_time_s(perf, start_alt_m, task_alt_m, climb_m_s)
    climb = task_alt_m > start_alt_m
    if need_s <= 0.0 or abs((perf.climb_airspeed_ratio if climb else perf.sink_airspeed_ratio) - perf.airspeed_ratio) \
            <= SMALL_RATIO_CHANGE:
        return perf
    level_s = level_time_s()
    return perf.changing_height(climb, need_s / level_s if level_s > need_s else 1.0)


def ground_velocity(heading_deg: float, v: float, we: float, wn: float) -> tuple[float, float]:
    """(east, north) ground velocity, m/s, of a nose on `heading_deg` at airspeed `v` in the wind (we, wn)."""
    th = math.radians(90.0 - heading_deg)
    return v * math.cos(th) + we, v * math.sin(th) + wn


def _straight(pose: dubins.Pose, time_s: float, v: float, we: float, wn: float) -> dubins.Pose:
    """The ground pose after holding the heading for `time_s` at airspeed v in the wind."""
    ge, gn = ground_velocity(pose.heading_deg, v, we, wn)
    return dubins.Pose(pose.east_m + ge * time_s, pose.north_m + gn * time_s, pose.heading_deg)


@dataclass(frozen=True)
class Approach:
    """One approach to a point: the roll-in lag `lag_s` flown straight on, then the Dubins-in-wind
    `path` (turn, straight) to the point. time_s is the whole, to the point itself."""

    lag_s: float
    path: dubins.WindPath

    @property
    def time_s(self) -> float:
        return self.lag_s + self.path.time_s

    @property
    def arrival_heading_deg(self) -> float:
        return self.path.arrival_heading_deg


def _turn_then_straight(pose: dubins.Pose, r: float, v: float, we: float, wn: float) -> dubins.WindPath:
    """The minimum-time turn-then-straight path to the origin, near-ties going right (TURN_TIE_S)."""
    wp = dubins.path_to_point_in_wind(pose, 0.0, 0.0, r, v, we, wn, cc=False)
    if wp.air_path.word.turns[0] is not dubins.Turn.LEFT or wp.air_path.turn_angles_deg[0] < 120.0:
        return wp  # a tie needs the point about astern: both turns long
    try:
        right = dubins.path_to_point_in_wind(pose, 0.0, 0.0, r, v, we, wn, cc=False, first_turn=dubins.Turn.RIGHT)
    except DynamicsInputError:
        return wp
    return right if right.time_s <= wp.time_s + TURN_TIE_S else wp


def direct_approach(pose: dubins.Pose, perf: LegPerformance, we: float, wn: float) -> Approach:
    """The minimum-time turn-then-straight path from `pose` to the point at the origin. When that
    path starts with a real turn, the aircraft is taken to go on straight for the turn-entry lag
    before the ideal turn begins."""
    r, v = perf.turn_radius_m, perf.tas_m_s
    lag = perf.turn_entry_lag_s
    if lag > 0.0:
        # planned as if it turns (the usual case); kept if the path from the lag point does turn
        wp = _turn_then_straight(_straight(pose, lag, v, we, wn), r, v, we, wn)
        if wp.air_path.word.turns[0] is not dubins.Turn.STRAIGHT and wp.air_path.turn_angles_deg[0] >= SMALL_TURN_DEG:
            return Approach(lag, wp)
    return Approach(0.0, _turn_then_straight(pose, r, v, we, wn))


class PointKind(enum.Enum):
    """What a point of a task flight is for."""

    DETOUR = "detour"  # spends a planned wait flying, abeam the way to the task
    APPROACH = "approach"  # an off-height pass over the target before a loop back to it
    LOOP = "loop"  # the far point of a loop back: a turnaround, a descent's or a wait's
    TASK = "task"  # the task itself, over the target at the task altitude


@dataclass(frozen=True)
class PathPoint:
    """One waypoint of a task flight in the target's local frame (metres east/north of it), the
    model time from the leg's start to its acceptance, and the pose (ground position, nose) there."""

    kind: PointKind
    east_m: float
    north_m: float
    time_s: float
    pose: dubins.Pose
    words: str


@dataclass(frozen=True)
class LegPath:
    """The waypoints one leg flies to its task, in order (the last is the task), and the performance they were
    timed with (the leg's height change's airspeed in it: `LegPerformance.changing_height`)."""

    points: tuple[PathPoint, ...]
    perf: LegPerformance

    @property
    def time_s(self) -> float:
        """Model time from the leg's start to the task's acceptance, seconds."""
        return self.points[-1].time_s

    @property
    def end(self) -> dubins.Pose:
        """Where (and heading how) the aircraft is when the task is accepted: the next leg's start."""
        return self.points[-1].pose

    @property
    def passes(self) -> int:
        """How many times the leg comes over the target (2: an approach pass, then the loop back)."""
        return 1 + sum(p.kind is PointKind.APPROACH for p in self.points)


def reach(pose: dubins.Pose, east_m: float, north_m: float, perf: LegPerformance, we: float, wn: float,
          radius_m: float = ACCEPTANCE_RADIUS_M, approach: Approach | None = None) -> tuple[float, dubins.Pose, Approach]:
    """Fly from `pose` to the waypoint (east_m, north_m) as an autopilot does: turn toward it at the
    bank limit, straight at it, and count it reached on entering its acceptance circle. `approach`: the
    `direct_approach` to it from `pose` with `perf`, when the caller has it already (it is not solved again).

    Returns (time_s to acceptance, pose at acceptance, the approach). The acceptance point lies
    `radius_m` before the point on the final straight (or where the straight begins, if shorter)."""
    a = approach or direct_approach(dubins.Pose(pose.east_m - east_m, pose.north_m - north_m, pose.heading_deg), perf, we, wn)
    path = a.path.air_path
    final_s = path.segments_m[-1] / perf.tas_m_s if path.word.turns[-1] is dubins.Turn.STRAIGHT else 0.0
    ge, gn = ground_velocity(a.arrival_heading_deg, perf.tas_m_s, we, wn)
    gs = math.hypot(ge, gn)
    cut_s = min(radius_m / gs, final_s) if gs > 0.0 else 0.0
    end = dubins.Pose(east_m - ge * cut_s, north_m - gn * cut_s, a.arrival_heading_deg)
    return a.time_s - cut_s, end, a


def _point(kind: PointKind, pose: dubins.Pose, east_m: float, north_m: float, perf: LegPerformance, we: float,
           wn: float, t0_s: float) -> PathPoint:
    t, end, a = reach(pose, east_m, north_m, perf, we, wn)
    return PathPoint(kind, east_m, north_m, t0_s + t, end, a.path.air_path.word.value)


def point_ahead(kind: PointKind, pose: dubins.Pose, out_m: float, perf: LegPerformance, we: float, wn: float,
                t0_s: float) -> PathPoint:
    """The waypoint `out_m` ahead of `pose` on its ground track, flown straight on and reached at its acceptance
    circle: what `_point` gives there, in closed form (a loop's far point; the loops of a table took 80 % of its
    time, half of it solving for those)."""
    ge, gn = ground_velocity(pose.heading_deg, perf.tas_m_s, we, wn)
    gs = math.hypot(ge, gn)
    t = out_m / gs - min(ACCEPTANCE_RADIUS_M / gs, out_m / gs)
    return PathPoint(kind, pose.east_m + ge / gs * out_m, pose.north_m + gn / gs * out_m, t0_s + t,
                     dubins.Pose(pose.east_m + ge * t, pose.north_m + gn * t, pose.heading_deg), "S")


def _loop(pose: dubins.Pose, perf: LegPerformance, we: float, wn: float, need_s: float, t0_s: float) -> tuple[PathPoint, PathPoint]:
    """The loop back to the target (origin) from `pose` near it: out along the ground track to a far
    point, then back. The far point lies at least two turn radii (plus the acceptance radius) out,
    so that the way back is an ordinary turn-and-straight clear of the turn circles; further when
    the loop must take `need_s` (a height change or a wait): its time grows continuously with it."""
    ge, gn = ground_velocity(pose.heading_deg, perf.tas_m_s, we, wn)
    gs = math.hypot(ge, gn)

    def flown(out_m: float) -> tuple[PathPoint, PathPoint]:
        far = point_ahead(PointKind.LOOP, pose, out_m, perf, we, wn, t0_s)
        return far, _point(PointKind.TASK, far.pose, 0.0, 0.0, perf, we, wn, far.time_s)

    lo = 2.0 * perf.turn_radius_m + ACCEPTANCE_RADIUS_M
    out = _stretch(flown, lo, lo + max(100.0, 0.5 * gs * need_s), t0_s + need_s, math.inf)
    assert out is not None  # unbounded: a loop can always be made long enough
    return out


def _stretch(flown: Callable[[float], tuple[PathPoint, PathPoint]], lo: float, hi: float, need_s: float,
             limit: float) -> tuple[PathPoint, PathPoint] | None:
    """The flight `flown(x)` whose task time is `need_s` (to 0.02 s, not less), for the smallest such x >= lo:
    the time grows about linearly with x, so regula falsi (Illinois) takes a handful of flights. None when
    even `limit` is not enough."""
    a, fa = lo, flown(lo)
    if fa[1].time_s >= need_s:
        return fa
    b, fb = hi, flown(hi)
    while fb[1].time_s < need_s:
        if b >= limit:
            return None
        a, fa, b = b, fb, min(limit, 2.0 * b - lo)
        fb = flown(b)
    ga, gb = fa[1].time_s - need_s, fb[1].time_s - need_s
    side = 0
    while gb > 0.02 and b - a > 0.05:
        x = b - gb * (b - a) / (gb - ga)
        x = min(max(x, a + 0.01 * (b - a)), b - 0.01 * (b - a))
        fx = flown(x)
        gx = fx[1].time_s - need_s
        if gx >= 0.0:
            b, fb, gb = x, fx, gx
            if side == 1:
                ga *= 0.5
            side = 1
        else:
            a, fa, ga = x, fx, gx
            if side == -1:
                gb *= 0.5
            side = -1
    return fb


def _detour(pose: dubins.Pose, perf: LegPerformance, we: float, wn: float, need_s: float) -> tuple[PathPoint, PathPoint] | None:
    """A via point abeam the middle of the line pose → target (origin) that makes the flight through it
    take `need_s`, on the side the aircraft already heads to, at least DETOUR_CLEARANCE turn radii
    from both ends, so that the turn at either end meets its point well outside the turn circle
    (near its edge, a gust decides whether the autopilot meets it or flies a loop). None when even
    the nearest such point makes the task late, or when 50 km abeam would not take that long."""
    e0, n0 = pose.east_m, pose.north_m
    length = math.hypot(e0, n0)
    if length < 1.0:
        return None
    ue, un = -e0 / length, -n0 / length  # unit vector start → target
    th = math.radians(90.0 - pose.heading_deg)
    side = 1.0 if -un * math.cos(th) + ue * math.sin(th) >= 0.0 else -1.0  # left of the line if heading there
    pe, pn = -un * side, ue * side
    r = perf.turn_radius_m

    def flown(abeam_m: float) -> tuple[PathPoint, PathPoint]:
        via = _point(PointKind.DETOUR, pose, e0 + 0.5 * length * ue + abeam_m * pe, n0 + 0.5 * length * un + abeam_m * pn,
                     perf, we, wn, 0.0)
        return via, _point(PointKind.TASK, via.pose, 0.0, 0.0, perf, we, wn, via.time_s)

    clear = DETOUR_CLEARANCE * r
    lo = math.sqrt(max(0.0, clear * clear - 0.25 * length * length))
    out = _stretch(flown, lo, lo + max(2.0 * r, 0.5 * perf.tas_m_s * need_s), need_s, 50_000.0)
    if out is not None and out[1].time_s > need_s + WAIT_LEAD_S:
        return None  # the shortest detour is longer than the wait: the pacing spends it instead
    return out


def leg_path(pose: dubins.Pose, start_alt_m: float, task_alt_m: float, perf: LegPerformance, we: float, wn: float,
             *, turnaround: bool = False, wait_s: float = 0.0) -> LegPath:
    """The waypoints a leg flies from `pose` (in the target's local frame, target at the origin) to its
    task at `task_alt_m`, and their model times.

    - A turnaround (an attack right after classifying the same target: `pose` is the classify's
      acceptance) is a loop back: out along the track, then back to the target.
    - Any other leg flies straight at the target. When that is too short for the height change at
      the guidance's climb/sink rate, it passes over the target off height (an APPROACH point) and
      loops back, the loop stretched to what the height change needs.
    - `wait_s` is how long the plan wants the leg to take beyond the path above (a departure
      delay, a wait for another vehicle): longer than `PACED_WAIT_S`, it is flown, by stretching a
      loop, else by a detour abeam the way; it aims `WAIT_LEAD_S` early, the executive's pacing
      taking the rest. Waits no flown path can give are left to the pacing.
    """
    need_s = altitude_time_s(perf, start_alt_m, task_alt_m)
    if turnaround:
        perf = over_height_change(perf, start_alt_m, task_alt_m, lambda: _loop(pose, perf, we, wn, need_s, 0.0)[1].time_s)
        base = LegPath(_loop(pose, perf, we, wn, need_s, 0.0), perf)
        if wait_s <= PACED_WAIT_S:
            return base
        return LegPath(_loop(pose, perf, we, wn, base.time_s + wait_s - WAIT_LEAD_S, 0.0), perf)
    task = _point(PointKind.TASK, pose, 0.0, 0.0, perf, we, wn, 0.0)
    changing = over_height_change(perf, start_alt_m, task_alt_m, lambda: task.time_s)
    if changing is not perf:
        perf = changing
        task = _point(PointKind.TASK, pose, 0.0, 0.0, perf, we, wn, 0.0)
    if task.time_s >= need_s:
        if wait_s > PACED_WAIT_S:
            detour = _detour(pose, perf, we, wn, task.time_s + wait_s - WAIT_LEAD_S)
            if detour is not None:
                return LegPath(detour, perf)
        return LegPath((task,), perf)
    over = replace(task, kind=PointKind.APPROACH)
    base = LegPath((over, *_loop(over.pose, perf, we, wn, need_s - over.time_s, over.time_s)), perf)
    if wait_s <= PACED_WAIT_S:
        return base
    return LegPath((over, *_loop(over.pose, perf, we, wn, base.time_s + wait_s - WAIT_LEAD_S - over.time_s, over.time_s)), perf)


def accepted_at(target: GeoPoint, heading_deg: float, perf: LegPerformance, we: float, wn: float,
                radius_m: float = ACCEPTANCE_RADIUS_M) -> GeoPoint:
    """Where a pass over `target` with the nose on `heading_deg` is accepted: `radius_m` before it on
    the ground track (the next leg starts there). Altitude: the target's."""
    ge, gn = ground_velocity(heading_deg, perf.tas_m_s, we, wn)
    gs = math.hypot(ge, gn)
    return LocalFrame(target).from_enu(-radius_m * ge / gs, -radius_m * gn / gs).with_alt(target.alt_m)


@dataclass(frozen=True)
class Visit:
    """One task of a vehicle's route: the target's ground position, the task, the task altitude
    (AMSL, `TaskHeights.alt_m`) and the plan's time for it (mission seconds; None: as soon as flown)."""

    target: GeoPoint
    task: Task
    alt_m: float
    planned_time_s: float | None = None


@dataclass(frozen=True)
class FlownPoint:
    """One waypoint of a route as flown: its kind, position (alt: the altitude commanded there), the
    model's mission time at its acceptance, the index of the visit it leads to, and, for the loop
    point of a classify → attack turnaround, `turnaround` True."""

    kind: PointKind
    position: GeoPoint
    time_s: float
    visit: int
    turnaround: bool = False
    leg_start_s: float = 0.0  # the model's time at which the leg to this point's visit begins


def is_turnaround(previous: Visit | None, visit: Visit) -> bool:
    """True when `visit` is an attack right after classifying the same target (the loop back)."""
    return (previous is not None and previous.task is Task.CLASSIFY and visit.task is Task.ATTACK
            and previous.target.lat_deg == visit.target.lat_deg and previous.target.lon_deg == visit.target.lon_deg)


def _route_legs(start: GeoPoint, heading_deg: float, visits: Sequence[Visit], perf: LegPerformance, we: float, wn: float,
                start_time_s: float) -> Iterator[tuple[int, LocalFrame, dubins.Pose, LegPath, float, bool]]:
    """Each leg of a route as `route_points` flies it: (visit index, the target's frame, the leg's start pose in
    it, the leg, its start time, whether it is a turnaround)."""
    here, heading, alt, now = start, heading_deg % 360.0, start.alt_m, start_time_s
    for k, visit in enumerate(visits):
        frame = LocalFrame(visit.target)
        e, n = frame.to_enu_deg(here.lat_deg, here.lon_deg)
        pose = dubins.Pose(e, n, heading)
        turn = is_turnaround(visits[k - 1] if k else None, visit)
        path = leg_path(pose, alt, visit.alt_m, perf, we, wn, turnaround=turn)
        if visit.planned_time_s is not None and visit.planned_time_s - now - path.time_s > PACED_WAIT_S:
            path = leg_path(pose, alt, visit.alt_m, perf, we, wn, turnaround=turn, wait_s=visit.planned_time_s - now - path.time_s)
        yield k, frame, pose, path, now, turn
        end = path.end
        here, heading, alt = frame.from_enu(end.east_m, end.north_m), end.heading_deg, visit.alt_m
        now += path.time_s
        if visit.planned_time_s is not None:
            now = max(now, visit.planned_time_s)


def route_points(start: GeoPoint, heading_deg: float, visits: Sequence[Visit], perf: LegPerformance,
                 wind_speed_m_s: float = 0.0, wind_from_deg: float = 0.0, start_time_s: float = 0.0) -> list[FlownPoint]:
    """Every waypoint a vehicle flies through its route from `start` (nose on `heading_deg`, at
    `start_time_s`), leg by leg (`leg_path`) in the forecast wind: each leg starts where the last
    task was accepted, and spends the wait the plan has before its task (the planned time less the
    time the aircraft is expected there: the model's, or the planned time of the task before when
    it would be early there, the executive pacing it to that)."""
    we, wn = dubins.wind_vector_m_s(wind_speed_m_s, wind_from_deg)
    return [FlownPoint(p.kind, frame.from_enu(p.east_m, p.north_m).with_alt(visits[k].alt_m), now + p.time_s, k,
                       turn and p.kind is PointKind.LOOP, now)
            for k, frame, _, path, now, turn in _route_legs(start, heading_deg, visits, perf, we, wn, start_time_s)
            for p in path.points]


def leg_starts(start: GeoPoint, heading_deg: float, visits: Sequence[Visit], perf: LegPerformance,
               wind_speed_m_s: float = 0.0, wind_from_deg: float = 0.0, start_time_s: float = 0.0) -> list[tuple[GeoPoint, float]]:
    """Where each visit's leg starts as `route_points` flies the route: the position (alt: the altitude flown
    there) and nose heading at the previous visit's acceptance, after that leg's waits, detours and loops; the
    first leg starts at `start` on `heading_deg`."""
    we, wn = dubins.wind_vector_m_s(wind_speed_m_s, wind_from_deg)
    return [(frame.from_enu(pose.east_m, pose.north_m).with_alt(visits[k - 1].alt_m if k else start.alt_m), pose.heading_deg)
            for k, frame, pose, _, _, _ in _route_legs(start, heading_deg, visits, perf, we, wn, start_time_s)]


def route_track(start: GeoPoint, heading_deg: float, visits: Sequence[Visit], perf: LegPerformance,
                wind_speed_m_s: float = 0.0, wind_from_deg: float = 0.0, step_s: float = 2.0) -> list[GeoPoint]:
    """The ground track the model flies through `route_points`' waypoints (its turns and straights, each way
    point by `reach`), sampled every `step_s` of model time and at every waypoint: what a map draws as a
    planned route."""
    we, wn = dubins.wind_vector_m_s(wind_speed_m_s, wind_from_deg)
    track = [start]
    for _, frame, pose, path, _, _ in _route_legs(start, heading_deg, visits, perf, we, wn, 0.0):
        prev_s = 0.0
        for p in path.points:
            a = reach(pose, p.east_m, p.north_m, path.perf, we, wn)[2]
            ge, gn = ground_velocity(pose.heading_deg, path.perf.tas_m_s, we, wn)
            for i in range(1, int((p.time_s - prev_s) / step_s) + 1):
                t = i * step_s
                if t < a.lag_s:  # the roll-in, flown straight on
                    e, n = pose.east_m + ge * t, pose.north_m + gn * t
                else:
                    e, n = a.path.ground_at(t - a.lag_s)
                    e, n = e + p.east_m, n + p.north_m
                track.append(frame.from_enu(e, n))
            track.append(frame.from_enu(p.pose.east_m, p.pose.north_m))
            pose, prev_s = p.pose, p.time_s
    return track
