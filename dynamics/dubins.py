"""Dubins paths (the six words, and free-heading paths to a point) and their minimum-time form in steady wind.

Geometry is planar, in metres, in a local east/north frame (`dynamics.geodesy.LocalFrame` gives
one). At the public boundary headings are aviation headings: degrees clockwise from north, [0, 360).
Inside, the classic formulas use the mathematical angle `theta` (radians counter-clockwise from
east); `_theta(heading_deg)` and `_heading_deg(theta)` convert. A left turn (`L`) is
counter-clockwise seen from above (heading decreasing), a right turn (`R`) clockwise.

Three layers:

- `shortest_path(start, end, radius_m)`: the shortest of the six Dubins words LSL, RSR, LSR, RSL,
  RLR, LRL between two poses (Dubins 1957; formulas as in Shkel & Lumelsky 2001 / A. Walker's
  `dubins` library, which does not build on Python 3.11 here and is therefore re-implemented).
- `path_to_point(start, east_m, north_m, radius_m)`: the shortest path from a pose to a point with
  the arrival heading free; by Bui, Souères, Boissonnat & Laumond (1994) it is of type CS or CC,
  so the four candidates LS, RS, LR, RL are compared.
- `path_to_point_in_wind(...)`: a constant-airspeed, bank-limited aircraft in a steady wind flies a
  Dubins path in the *air* frame (the air mass moves with the wind), so reaching a fixed ground
  point at time T means reaching, in the air frame, the virtual target `p - W T` that moves
  against the wind. The minimum time is the smallest root of `L(p - W T) / V = T`, found by a
  fixed-point iteration (a contraction with factor |W|/V while the path type does not change)
  with a scan-and-bisect fallback where the path length jumps (virtual target crossing a turn
  circle). The ground track is the air path plus `W t`: its turns are trochoids, but no trochoid
  has to be solved for.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from dynamics.errors import DynamicsInputError

_TWO_PI = 2.0 * math.pi
_EPS = 1e-10


class Turn(enum.Enum):
    """A segment kind: a left or right turn at the path radius, or straight."""

    LEFT = "L"
    RIGHT = "R"
    STRAIGHT = "S"


class Word(enum.Enum):
    """The six Dubins words between two poses, and the four free-heading words to a point."""

    LSL = "LSL"
    RSR = "RSR"
    LSR = "LSR"
    RSL = "RSL"
    RLR = "RLR"
    LRL = "LRL"
    LS = "LS"
    RS = "RS"
    LR = "LR"
    RL = "RL"

    @property
    def turns(self) -> tuple[Turn, ...]:
        """The segment kinds of this word, in order."""
        return _TURNS[self]


_TURNS = {w: tuple(Turn(c) for c in w.value) for w in Word}  # Word.turns, looked up (tables ask it ~10^5 times)


@dataclass(frozen=True)
class Pose:
    """A planar pose: east_m and north_m in a local frame, heading_deg clockwise from north."""

    east_m: float
    north_m: float
    heading_deg: float

    def __post_init__(self) -> None:
        for name in ("east_m", "north_m", "heading_deg"):
            if not math.isfinite(getattr(self, name)):
                raise DynamicsInputError(f"Pose.{name}: expected a finite number, found {getattr(self, name)!r}")


@dataclass(frozen=True)
class DubinsPath:
    """A curvature-bounded path: start pose, turn radius, word and segment lengths (metres).

    `segments_m[i]` is the arc length of segment `i` of `word` (for turns: radius times the angle
    turned). `end` is the pose reached after `length_m`.
    """

    start: Pose
    radius_m: float
    word: Word
    segments_m: tuple[float, ...]

    @property
    def length_m(self) -> float:
        """Total path length in metres."""
        return float(sum(self.segments_m))

    def pose_at(self, s_m: float) -> Pose:
        """The pose after arc length `s_m` along the path (clamped to [0, length_m])."""
        s = min(max(s_m, 0.0), self.length_m)
        x, y, th = self.start.east_m, self.start.north_m, _theta(self.start.heading_deg)
        for turn, seg in zip(self.word.turns, self.segments_m):
            step = min(seg, s)
            x, y, th = _advance(x, y, th, turn, step, self.radius_m)
            s -= step
            if s <= 0.0:
                break
        return Pose(x, y, _heading_deg(th))

    @property
    def end(self) -> Pose:
        """The pose at the end of the path."""
        return self.pose_at(self.length_m)

    @property
    def turn_angles_deg(self) -> tuple[float, ...]:
        """The heading change of each turn segment in degrees (positive), straight segments skipped."""
        return tuple(
            math.degrees(seg / self.radius_m) for turn, seg in zip(self.word.turns, self.segments_m) if turn is not Turn.STRAIGHT
        )


def _theta(heading_deg: float) -> float:
    """Mathematical angle (rad, counter-clockwise from east) of an aviation heading in degrees."""
    return math.radians(90.0 - heading_deg)


def _heading_deg(theta: float) -> float:
    """Aviation heading in [0, 360) degrees of a mathematical angle in radians."""
    h = math.fmod(90.0 - math.degrees(theta), 360.0)
    h = h + 360.0 if h < 0.0 else h
    return 0.0 if h >= 360.0 else h


def _mod2pi(a: float) -> float:
    r = math.fmod(a, _TWO_PI)
    r = r + _TWO_PI if r < 0.0 else r
    # an angle a rounding error short of a full turn is no turn at all
    return 0.0 if r > _TWO_PI - 1e-9 else r


def _advance(x: float, y: float, th: float, turn: Turn, s: float, r: float) -> tuple[float, float, float]:
    """Move arc length `s` from (x, y, th) along one segment kind at radius `r`."""
    if turn is Turn.STRAIGHT:
        return x + s * math.cos(th), y + s * math.sin(th), th
    sign = 1.0 if turn is Turn.LEFT else -1.0
    dth = sign * s / r
    # chord form: exact for any angle, no centre needed
    x2 = x + sign * r * (math.sin(th + dth) - math.sin(th))
    y2 = y - sign * r * (math.cos(th + dth) - math.cos(th))
    return x2, y2, th + dth


def _check_radius(radius_m: float) -> None:
    if not (math.isfinite(radius_m) and radius_m > 0.0):
        raise DynamicsInputError(f"radius_m: expected a positive finite turn radius in metres, found {radius_m!r}")


def _words_normalised(alpha: float, beta: float, d: float) -> dict[Word, tuple[float, float, float]]:
    """Normalised (radius 1) segment parameters of every feasible word; angles in rad, straight in radii."""
    sa, sb, ca, cb = math.sin(alpha), math.sin(beta), math.cos(alpha), math.cos(beta)
    cab = math.cos(alpha - beta)
    out: dict[Word, tuple[float, float, float]] = {}

    p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
    if p2 >= -_EPS:
        tmp = math.atan2(cb - ca, d + sa - sb)
        out[Word.LSL] = (_mod2pi(tmp - alpha), math.sqrt(max(p2, 0.0)), _mod2pi(beta - tmp))

    p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
    if p2 >= -_EPS:
        tmp = math.atan2(ca - cb, d - sa + sb)
        out[Word.RSR] = (_mod2pi(alpha - tmp), math.sqrt(max(p2, 0.0)), _mod2pi(tmp - beta))

    p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb)
    if p2 >= -_EPS:
        p = math.sqrt(max(p2, 0.0))
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out[Word.LSR] = (_mod2pi(tmp - alpha), p, _mod2pi(tmp - _mod2pi(beta)))

    p2 = -2.0 + d * d + 2.0 * cab - 2.0 * d * (sa + sb)
    if p2 >= -_EPS:
        p = math.sqrt(max(p2, 0.0))
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out[Word.RSL] = (_mod2pi(alpha - tmp), p, _mod2pi(beta - tmp))

    c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
    if abs(c) <= 1.0 + _EPS:
        p = _mod2pi(_TWO_PI - math.acos(max(-1.0, min(1.0, c))))
        t = _mod2pi(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2.0)
        out[Word.RLR] = (t, p, _mod2pi(alpha - beta - t + p))

    c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
    if abs(c) <= 1.0 + _EPS:
        p = _mod2pi(_TWO_PI - math.acos(max(-1.0, min(1.0, c))))
        t = _mod2pi(-alpha - math.atan2(ca - cb, d + sa - sb) + p / 2.0)
        out[Word.LRL] = (t, p, _mod2pi(_mod2pi(beta) - alpha - t + p))
    return out


def all_paths(start: Pose, end: Pose, radius_m: float) -> list[DubinsPath]:
    """Every feasible Dubins word from `start` to `end` at turn radius `radius_m`, shortest first."""
    _check_radius(radius_m)
    dx, dy = end.east_m - start.east_m, end.north_m - start.north_m
    d = math.hypot(dx, dy) / radius_m
    phi = math.atan2(dy, dx) if d > 0.0 else 0.0
    alpha = _mod2pi(_theta(start.heading_deg) - phi)
    beta = _mod2pi(_theta(end.heading_deg) - phi)
    paths = []
    for word, (a, b, c) in _words_normalised(alpha, beta, d).items():
        middle = b * radius_m  # straight length or middle-arc length, both in metres
        paths.append(DubinsPath(start, radius_m, word, (a * radius_m, middle, c * radius_m)))
    paths.sort(key=lambda p: p.length_m)
    return paths


def shortest_path(start: Pose, end: Pose, radius_m: float) -> DubinsPath:
    """The shortest Dubins path from pose `start` to pose `end` at turn radius `radius_m` (metres)."""
    return all_paths(start, end, radius_m)[0]


def paths_to_point(
    start: Pose, east_m: float, north_m: float, radius_m: float, min_first_turn_deg: float = 0.0, cc: bool = True,
    first_turn: Turn | None = None,
) -> list[DubinsPath]:
    """Every feasible free-heading path (LS, RS, LR, RL) from `start` to the point, shortest first
    (with `first_turn`, only those whose first turn goes that way).

    With `cc` False only the turn-then-straight words LS and RS are considered (at least one is
    always feasible): the paths a turn-then-track guidance flies exactly.

    With `min_first_turn_deg` > 0 a candidate whose first turn is smaller gets one more full
    circle on that turn: the loop-back form, used when the point is where the aircraft already is
    (the classify-to-attack turnaround).
    """
    min_first = math.radians(min_first_turn_deg)

    def first(arc: float) -> float:
        return arc + _TWO_PI if arc < min_first - 1e-12 else arc

    _check_radius(radius_m)
    r = radius_m
    x0, y0, th0 = start.east_m, start.north_m, _theta(start.heading_deg)
    out: list[DubinsPath] = []
    for turn, sign in ((Turn.LEFT, 1.0), (Turn.RIGHT, -1.0)):
        if first_turn is not None and turn is not first_turn:
            continue
        cx, cy = x0 - sign * r * math.sin(th0), y0 + sign * r * math.cos(th0)
        vx, vy = east_m - cx, north_m - cy
        rho = math.hypot(vx, vy)
        start_angle = th0 - sign * math.pi / 2.0  # angle of the start point seen from the centre
        # C S: leave the turn circle on the tangent through the point
        if rho >= r * (1.0 - 1e-12):
            gamma = math.acos(min(1.0, r / rho))
            beta = math.atan2(vy, vx)
            tangent_angle = beta - sign * gamma
            arc = _mod2pi(sign * (tangent_angle - start_angle))
            straight = math.sqrt(max(rho * rho - r * r, 0.0))
            word = Word.LS if turn is Turn.LEFT else Word.RS
            out.append(DubinsPath(start, r, word, (first(arc) * r, straight)))
        # C C: turn, then the opposite turn on a circle tangent to the first that passes through the point
        if cc and r * (1.0 - 1e-12) <= rho <= 3.0 * r * (1.0 + 1e-12):
            # second centre c2: |c2 - c1| = 2r and |p - c2| = r (two circle intersections)
            cos_a = (4.0 * r * r + rho * rho - r * r) / (4.0 * r * rho)
            a = math.acos(max(-1.0, min(1.0, cos_a)))
            beta = math.atan2(vy, vx)
            for side in (1.0, -1.0):
                c2_angle = beta + side * a  # direction from c1 to c2
                arc1 = _mod2pi(sign * (c2_angle - start_angle))
                c2x, c2y = cx + 2.0 * r * math.cos(c2_angle), cy + 2.0 * r * math.sin(c2_angle)
                switch_angle = c2_angle + math.pi  # the switch point seen from c2
                end_angle = math.atan2(north_m - c2y, east_m - c2x)
                arc2 = _mod2pi(-sign * (end_angle - switch_angle))
                word = Word.LR if turn is Turn.LEFT else Word.RL
                out.append(DubinsPath(start, r, word, (first(arc1) * r, arc2 * r)))
    out.sort(key=lambda p: p.length_m)
    return out


def path_to_point(
    start: Pose, east_m: float, north_m: float, radius_m: float, min_first_turn_deg: float = 0.0, cc: bool = True,
    first_turn: Turn | None = None,
) -> DubinsPath:
    """The shortest path from pose `start` to the point (east_m, north_m), arrival heading free.

    `min_first_turn_deg`, `cc`, `first_turn`: see `paths_to_point` (loop-back paths, turn-then-straight
    only, one turn direction). Raises DynamicsInputError when no path turns that way.
    """
    paths = paths_to_point(start, east_m, north_m, radius_m, min_first_turn_deg, cc, first_turn)
    if not paths:
        raise DynamicsInputError(f"no path to the point turns {first_turn.name.lower() if first_turn else 'at all'} first")
    return paths[0]


@dataclass(frozen=True)
class WindPath:
    """The minimum-time path to a ground point in steady wind.

    `air_path` is the Dubins path flown in the air mass (airspeed `airspeed_m_s`, turn radius in
    the air frame); `time_s` the time to reach the ground point; `wind_east_m_s`, `wind_north_m_s`
    the wind velocity (where the air goes *to*). The arrival heading (where the nose points) is
    `air_path.end.heading_deg`; the ground track is `ground_at(t)`.
    """

    air_path: DubinsPath
    time_s: float
    airspeed_m_s: float
    wind_east_m_s: float
    wind_north_m_s: float

    def ground_at(self, time_s: float) -> tuple[float, float]:
        """Ground (east_m, north_m) at `time_s` after the start (clamped to the path's end)."""
        t = min(max(time_s, 0.0), self.time_s)
        p = self.air_path.pose_at(self.airspeed_m_s * t)
        # the air path is drawn from the start; the air mass carries it by W t
        return p.east_m + self.wind_east_m_s * t, p.north_m + self.wind_north_m_s * t

    @property
    def arrival_heading_deg(self) -> float:
        """Heading (nose, degrees clockwise from north) on arrival at the point."""
        return self.air_path.end.heading_deg

    @property
    def arrival_course_deg(self) -> float:
        """Ground course (degrees clockwise from north) on arrival at the point."""
        th = _theta(self.arrival_heading_deg)
        ve = self.airspeed_m_s * math.cos(th) + self.wind_east_m_s
        vn = self.airspeed_m_s * math.sin(th) + self.wind_north_m_s
        return _heading_deg(math.atan2(vn, ve))


def wind_vector_m_s(speed_m_s: float, from_deg: float) -> tuple[float, float]:
    """(east, north) velocity of the air in m/s for a wind of `speed_m_s` blowing FROM `from_deg`."""
    to = math.radians(from_deg + 180.0)
    return speed_m_s * math.sin(to), speed_m_s * math.cos(to)


def path_to_point_in_wind(
    start: Pose,
    east_m: float,
    north_m: float,
    radius_m: float,
    airspeed_m_s: float,
    wind_east_m_s: float = 0.0,
    wind_north_m_s: float = 0.0,
    min_first_turn_deg: float = 0.0,
    cc: bool = True,
    first_turn: Turn | None = None,
) -> WindPath:
    """Minimum-time free-heading path from `start` to a fixed ground point in a steady wind.

    `start` is the ground position with the aircraft's heading (nose); radius_m is the air-frame
    turn radius, airspeed_m_s the true airspeed; the wind (m/s, east/north components of where the
    air goes) must be slower than the airspeed. Raises DynamicsInputError otherwise.
    `min_first_turn_deg` > 0 asks for a loop back (see `paths_to_point`): use it when the point is
    the start itself, where the zero-length path would otherwise be the answer. `cc` False
    restricts the air path to LS and RS (see `paths_to_point`); `first_turn` to paths that turn
    that way first (DynamicsInputError when none reaches the point).
    """
    _check_radius(radius_m)
    v = airspeed_m_s
    w = math.hypot(wind_east_m_s, wind_north_m_s)
    if not (math.isfinite(v) and v > 0.0):
        raise DynamicsInputError(f"airspeed_m_s: expected a positive finite airspeed, found {airspeed_m_s!r}")
    if not (math.isfinite(w) and w < v):
        raise DynamicsInputError(f"wind: expected a wind slower than the airspeed {v:.1f} m/s, found {w!r} m/s")

    def air_path(t: float) -> DubinsPath:
        return path_to_point(
            start, east_m - wind_east_m_s * t, north_m - wind_north_m_s * t, radius_m, min_first_turn_deg, cc, first_turn
        )

    if cc or min_first_turn_deg > 0.0:

        def g(t: float) -> float:
            return air_path(t).length_m / v

    else:
        # the hot path of flight-time tables: LS/RS lengths without building path objects
        th0 = _theta(start.heading_deg)
        x0, y0 = start.east_m, start.north_m
        s0, c0 = math.sin(th0), math.cos(th0)
        signs = (1.0, -1.0) if first_turn is None else (1.0,) if first_turn is Turn.LEFT else (-1.0,)

        def g(t: float) -> float:
            length = _cs_length(x0, y0, th0, s0, c0, east_m - wind_east_m_s * t, north_m - wind_north_m_s * t, radius_m, signs)
            if length == math.inf:  # what path_to_point raises: the point lies inside the one turn circle allowed
                air_path(t)
            return length / v

    t = g(0.0)
    if min_first_turn_deg > 0.0 and w > 0.0:
        # loop-back: the zero-time root is excluded by construction; lengths jump as the virtual
        # target slides past the start, so find the first crossing by scan and bisection
        t = _first_root(lambda s: g(s) - s, v, w, radius_m, t)
        return WindPath(air_path(t), t, v, wind_east_m_s, wind_north_m_s)
    if w == 0.0:
        return WindPath(air_path(0.0), t, v, wind_east_m_s, wind_north_m_s)
    t = _earliest_root(g, _breakpoints(start, east_m, north_m, wind_east_m_s, wind_north_m_s, radius_m), w / v)
    path = air_path(t)
    if first_turn is None and path.length_m < v * t * (1.0 - 1e-6) - 1e-6:
        # a root at a jump: the path becomes possible there (the virtual target crosses a turn circle) but
        # would arrive early, which no aircraft can (it cannot stop to wait): fly the other way round
        other = Turn.RIGHT if path.word.turns[0] is Turn.LEFT else Turn.LEFT
        try:
            return path_to_point_in_wind(start, east_m, north_m, radius_m, airspeed_m_s, wind_east_m_s, wind_north_m_s,
                                         min_first_turn_deg, cc, other)
        except DynamicsInputError:
            pass
    return WindPath(path, t, v, wind_east_m_s, wind_north_m_s)


def _cs_length(x0: float, y0: float, th0: float, s0: float, c0: float, px: float, py: float, r: float,
               signs: tuple[float, ...] = (1.0, -1.0)) -> float:
    """Length of the shorter of LS and RS (`signs`: 1 left, -1 right) from (x0, y0, th0) to (px, py):
    paths_to_point(cc=False)'s minimum; inf when none reaches the point."""
    best = math.inf
    for sign in signs:
        vx, vy = px - (x0 - sign * r * s0), py - (y0 + sign * r * c0)
        rho2 = vx * vx + vy * vy
        if rho2 < (r * (1.0 - 1e-12)) ** 2:
            continue
        rho = math.sqrt(rho2)
        gamma = math.acos(min(1.0, r / rho))
        arc = _mod2pi(sign * (math.atan2(vy, vx) - sign * gamma - (th0 - sign * math.pi / 2.0)))
        length = arc * r + math.sqrt(max(rho2 - r * r, 0.0))
        best = length if length < best else best
    return best


def _breakpoints(start: Pose, east_m: float, north_m: float, we: float, wn: float, r: float) -> list[float]:
    """Times t > 0 at which the virtual target p - W t crosses a circle of radius r or 3r about a
    turn centre of the start: the only places where the free-heading path length can jump (the CS
    paths lose or gain validity at r, the CC paths at 3r)."""
    th = _theta(start.heading_deg)
    a = we * we + wn * wn
    out = []
    for sign in (1.0, -1.0):
        dx = east_m - (start.east_m - sign * r * math.sin(th))
        dy = north_m - (start.north_m + sign * r * math.cos(th))
        b = -2.0 * (dx * we + dy * wn)
        for radius in (r, 3.0 * r):
            c = dx * dx + dy * dy - radius * radius
            disc = b * b - 4.0 * a * c
            if disc > 0.0:
                q = math.sqrt(disc)
                out.extend(t for t in ((-b - q) / (2.0 * a), (-b + q) / (2.0 * a)) if t > 0.0)
    return sorted(out)


def _earliest_root(g, breaks: list[float], contraction: float) -> float:  # type: ignore[no-untyped-def]
    """Smallest t >= 0 with g(t) <= t, where g is continuous with slope at most `contraction` < 1
    between the given breakpoints (so g(t) - t falls strictly inside each piece)."""
    edges = [0.0, *breaks]
    eps = 1e-9
    for k, a in enumerate(edges):
        fa = g(a + eps if a > 0.0 else 0.0) - a
        if fa <= 0.0:
            return a
        if k + 1 < len(edges):
            b = edges[k + 1]
            fb = g(b - eps) - b
            if fb > 0.0:
                continue
        else:
            b = a + fa / (1.0 - contraction) + 1e-6
            fb = g(b) - b
        # Illinois regula falsi on the bracket [a, b] with f(a) > 0 >= f(b)
        side = 0
        for _ in range(100):
            c = b - fb * (b - a) / (fb - fa)
            fc = g(c) - c
            if fc <= 0.0:
                b, fb = c, fc
                if side == -1:
                    fa *= 0.5
                side = -1
            else:
                a, fa = c, fc
                if side == 1:
                    fb *= 0.5
                side = 1
            if abs(fc) <= 1e-10 * max(1.0, b):
                return c
            if b - a <= 1e-10 * max(1.0, b):
                break
        return b
    raise DynamicsInputError("no time found at which the point can be reached in this wind")


def _first_root(f, v: float, w: float, radius_m: float, t0: float, stop: float | None = None) -> float | None:  # type: ignore[no-untyped-def]
    """Smallest t >= 0 with f(t) <= 0 (f(0) >= 0), by a scan then bisection; None if none before `stop`."""
    # any point is reachable in air-frame length t0*v + 2 turns; in time it closes at >= v - w
    horizon = (t0 * v + 2.0 * _TWO_PI * radius_m) / (v - w) + 1.0
    end = horizon if stop is None else stop
    step = max(0.05 * radius_m / v, 1e-3)
    lo = 0.0
    if f(lo) <= 0.0:
        return lo
    s = step
    while s <= end + 1e-12:
        if f(s) <= 0.0:
            hi = s
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if f(mid) <= 0.0:
                    hi = mid
                else:
                    lo = mid
            return hi
        lo = s
        s += step
    if stop is None:
        raise DynamicsInputError("no time found at which the point can be reached in this wind")
    return None
