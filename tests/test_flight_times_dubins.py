"""Pins dynamics.dubins against analytic geometry: endpoints, closed-form lengths, tangent constructions, wind."""

from __future__ import annotations

import math
import random

import pytest

from dynamics.dubins import (
    Pose,
    Turn,
    Word,
    all_paths,
    path_to_point,
    path_to_point_in_wind,
    paths_to_point,
    shortest_path,
    wind_vector_m_s,
)
from dynamics.errors import DynamicsInputError


def _angle_diff_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _random_pose(rng: random.Random, span_m: float) -> Pose:
    return Pose(rng.uniform(-span_m, span_m), rng.uniform(-span_m, span_m), rng.uniform(0.0, 360.0))


def test_every_word_ends_at_the_goal_pose() -> None:
    """Each of the six words, integrated segment by segment, reaches the goal position and heading."""
    rng = random.Random(7)
    seen: set[Word] = set()
    for _ in range(400):
        r = rng.uniform(50.0, 600.0)
        a, b = _random_pose(rng, 4.0 * r), _random_pose(rng, 4.0 * r)
        for p in all_paths(a, b, r):
            seen.add(p.word)
            e = p.end
            assert math.hypot(e.east_m - b.east_m, e.north_m - b.north_m) < 1e-6 * r
            assert _angle_diff_deg(e.heading_deg, b.heading_deg) < 1e-6
    assert seen == {Word.LSL, Word.RSR, Word.LSR, Word.RSL, Word.RLR, Word.LRL}


def test_straight_ahead_and_u_turn_lengths() -> None:
    """A goal straight ahead costs its distance; a U-turn onto the parallel track 2r away costs pi r."""
    r = 200.0
    p = shortest_path(Pose(0.0, 0.0, 90.0), Pose(1234.5, 0.0, 90.0), r)
    assert p.length_m == pytest.approx(1234.5, abs=1e-9)
    u = shortest_path(Pose(0.0, 0.0, 90.0), Pose(0.0, 2.0 * r, 270.0), r)
    assert u.word is Word.LSL or u.word is Word.LRL
    assert u.length_m == pytest.approx(math.pi * r, rel=1e-12)


def test_lsl_and_rsr_match_the_outer_tangent_construction() -> None:
    """LSL/RSR lengths equal arcs plus the centre-to-centre distance of the two turn circles."""
    rng = random.Random(3)
    for _ in range(200):
        r = rng.uniform(80.0, 400.0)
        a, b = _random_pose(rng, 5.0 * r), _random_pose(rng, 5.0 * r)
        for word, sign in ((Word.LSL, 1.0), (Word.RSR, -1.0)):
            ta, tb = math.radians(90.0 - a.heading_deg), math.radians(90.0 - b.heading_deg)
            c1 = (a.east_m - sign * r * math.sin(ta), a.north_m + sign * r * math.cos(ta))
            c2 = (b.east_m - sign * r * math.sin(tb), b.north_m + sign * r * math.cos(tb))
            straight = math.dist(c1, c2)
            ts = math.atan2(c2[1] - c1[1], c2[0] - c1[0])
            arc1 = (sign * (ts - ta)) % (2 * math.pi)
            arc2 = (sign * (tb - ts)) % (2 * math.pi)
            expected = r * (arc1 + arc2) + straight
            got = [p for p in all_paths(a, b, r) if p.word is word][0]
            assert got.length_m == pytest.approx(expected, rel=1e-9, abs=1e-6)


def test_shortest_is_the_minimum_and_csc_when_far() -> None:
    """The shortest path is no longer than any word, no shorter than the distance, and of CSC type beyond 4r."""
    rng = random.Random(11)
    for _ in range(300):
        r = 100.0
        a, b = _random_pose(rng, 1500.0), _random_pose(rng, 1500.0)
        paths = all_paths(a, b, r)
        best = shortest_path(a, b, r)
        assert best.length_m == min(p.length_m for p in paths)
        assert best.length_m >= math.hypot(b.east_m - a.east_m, b.north_m - a.north_m) - 1e-9
        if math.hypot(b.east_m - a.east_m, b.north_m - a.north_m) > 4.0 * r:
            assert best.word.turns[1] is Turn.STRAIGHT


def test_point_behind_has_the_closed_form_length() -> None:
    """A point d behind costs d + r (2 pi - 2 atan(d/r)) turning either way (LS = RS)."""
    r, d = 150.0, 900.0
    paths = paths_to_point(Pose(0.0, 0.0, 90.0), -d, 0.0, r)
    expected = d + r * (2.0 * math.pi - 2.0 * math.atan(d / r))
    ls = [p for p in paths if p.word is Word.LS][0]
    rs = [p for p in paths if p.word is Word.RS][0]
    assert ls.length_m == pytest.approx(expected, rel=1e-12)
    assert rs.length_m == pytest.approx(expected, rel=1e-12)


def test_point_on_the_turn_circle_is_one_arc() -> None:
    """A point a quarter turn round the left circle is reached by that quarter arc, pi r / 2, heading north."""
    r = 250.0
    p = path_to_point(Pose(0.0, 0.0, 90.0), r, r, r)
    assert p.length_m == pytest.approx(math.pi * r / 2.0, rel=1e-9)
    assert _angle_diff_deg(p.end.heading_deg, 0.0) < 1e-6


def test_free_heading_paths_reach_the_point_including_inside_the_circles() -> None:
    """Every LS/RS/LR/RL candidate ends on the point, also for points inside a turn circle."""
    rng = random.Random(5)
    inside = 0
    for _ in range(500):
        r = rng.uniform(50.0, 500.0)
        a = _random_pose(rng, 3.0 * r)
        px, py = a.east_m + rng.uniform(-3.0 * r, 3.0 * r), a.north_m + rng.uniform(-3.0 * r, 3.0 * r)
        paths = paths_to_point(a, px, py, r)
        assert paths, "a point is always reachable"
        for p in paths:
            e = p.end
            assert math.hypot(e.east_m - px, e.north_m - py) < 1e-6 * r
        if not any(p.word in (Word.LS,) for p in paths) or not any(p.word is Word.RS for p in paths):
            inside += 1
    assert inside > 10  # the sample did exercise points inside a turn circle


def test_wind_downwind_and_crabbed_crosswind_are_exact() -> None:
    """Downwind a straight leg takes D/(V+W); pre-crabbed in a crosswind it takes D/sqrt(V^2-W^2)."""
    v, w, d, r = 50.0, 10.0, 3000.0, 300.0
    we, wn = wind_vector_m_s(w, 180.0)  # from the south: the air moves north
    assert (we, wn) == pytest.approx((0.0, w), abs=1e-12)
    down = path_to_point_in_wind(Pose(0.0, 0.0, 0.0), 0.0, d, r, v, we, wn)
    assert down.time_s == pytest.approx(d / (v + w), rel=1e-9)
    we, wn = wind_vector_m_s(w, 270.0)  # from the west: the air moves east
    crab_deg = -math.degrees(math.asin(w / v))
    cross = path_to_point_in_wind(Pose(0.0, 0.0, crab_deg % 360.0), 0.0, d, r, v, we, wn)
    assert cross.time_s == pytest.approx(d / math.sqrt(v * v - w * w), rel=1e-9)
    assert _angle_diff_deg(cross.arrival_course_deg, 0.0) < 1e-6


def _integrate(path, v: float, we: float, wn: float, dt: float = 0.005) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """Fly the air path kinematically (constant airspeed, turn rate v/r per segment) in the wind; ground end."""
    x, y = path.start.east_m, path.start.north_m
    th = math.radians(90.0 - path.start.heading_deg)
    for turn, seg in zip(path.word.turns, path.segments_m):
        rate = {Turn.LEFT: v / path.radius_m, Turn.RIGHT: -v / path.radius_m, Turn.STRAIGHT: 0.0}[turn]
        n = max(1, math.ceil(seg / v / dt))
        h = seg / v / n
        for _ in range(n):
            # midpoint rule on heading: second-order accurate
            mid = th + 0.5 * rate * h
            x += (v * math.cos(mid) + we) * h
            y += (v * math.sin(mid) + wn) * h
            th += rate * h
    return x, y


def test_wind_path_flown_kinematically_hits_the_point_at_its_time() -> None:
    """Integrating the planned air path with the wind drift lands on the ground point at time_s."""
    rng = random.Random(19)
    for _ in range(40):
        v = rng.uniform(30.0, 90.0)
        r = rng.uniform(150.0, 700.0)
        we, wn = wind_vector_m_s(rng.uniform(0.0, 10.0), rng.uniform(0.0, 360.0))
        a = _random_pose(rng, 100.0)
        px, py = rng.uniform(-5000.0, 5000.0), rng.uniform(-5000.0, 5000.0)
        wp = path_to_point_in_wind(a, px, py, r, v, we, wn)
        assert wp.air_path.length_m == pytest.approx(v * wp.time_s, rel=1e-9)
        x, y = _integrate(wp.air_path, v, we, wn)
        assert math.hypot(x - px, y - py) < 0.05
        gx, gy = wp.ground_at(wp.time_s)
        assert math.hypot(gx - px, gy - py) < 1e-6 * r


def test_turnaround_in_wind_returns_to_the_start_point() -> None:
    """From over a point, the loop back to it in wind ends there, at about one turn's time."""
    v, r = 50.0, 300.0
    for from_deg in (0.0, 45.0, 90.0, 200.0):
        we, wn = wind_vector_m_s(8.0, from_deg)
        wp = path_to_point_in_wind(Pose(0.0, 0.0, 90.0), 0.0, 0.0, r, v, we, wn, min_first_turn_deg=180.0)
        x, y = _integrate(wp.air_path, v, we, wn)
        assert math.hypot(x, y) < 0.05
        assert 0.5 * 2 * math.pi * r / v < wp.time_s < 1.5 * 2 * math.pi * r / v
        assert wp.air_path.turn_angles_deg[0] >= 180.0


def test_turnaround_closed_forms() -> None:
    """Calm loop back is one circle, 2 pi r / V; into a headwind along the track, 2 pi r / (V - W)."""
    v, r, w = 50.0, 300.0, 6.0
    calm = path_to_point_in_wind(Pose(0.0, 0.0, 90.0), 0.0, 0.0, r, v, min_first_turn_deg=180.0)
    assert calm.time_s == pytest.approx(2 * math.pi * r / v, rel=1e-9)
    we, wn = wind_vector_m_s(w, 90.0)  # heading east into a wind from the east
    head = path_to_point_in_wind(Pose(0.0, 0.0, 90.0), 0.0, 0.0, r, v, we, wn, min_first_turn_deg=180.0)
    assert head.time_s == pytest.approx(2 * math.pi * r / (v - w), rel=1e-6)


def test_bad_inputs_raise_input_errors() -> None:
    """A non-positive radius, a wind at least the airspeed and non-finite poses are input errors."""
    with pytest.raises(DynamicsInputError, match="radius_m"):
        shortest_path(Pose(0, 0, 0), Pose(1, 1, 0), 0.0)
    with pytest.raises(DynamicsInputError, match="wind"):
        path_to_point_in_wind(Pose(0, 0, 0), 100.0, 0.0, 100.0, 20.0, 25.0, 0.0)
    with pytest.raises(DynamicsInputError, match="east_m"):
        Pose(float("nan"), 0.0, 0.0)
