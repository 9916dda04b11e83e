"""Pins the executive's pacing arithmetic and how `avops run` spends a departure delay, against closed forms."""

from __future__ import annotations

import math

import pytest

from mission.executive import slowest_arrival_s
from mission.run import pacing_floor_m_s, pacing_top_m_s


def test_slowest_arrival_closed_forms() -> None:
    """Slowing from 90 to 63 m/s at 0.6 m/s^2 takes 45 s and 3442.5 m; beyond, the floor speed; within, the quadratic."""
    assert slowest_arrival_s(10_000.0, 90.0, 0.0, 63.0, 0.6) == pytest.approx(45.0 + (10_000.0 - 3442.5) / 63.0, abs=1e-9)
    assert slowest_arrival_s(1000.0, 90.0, 0.0, 63.0, 0.6) == pytest.approx((90.0 - math.sqrt(8100.0 - 1200.0)) / 0.6, abs=1e-9)
    # continuous where the slowing ends
    assert slowest_arrival_s(3442.5, 90.0, 0.0, 63.0, 0.6) == pytest.approx(45.0, abs=1e-9)
    # a 5 m/s tailwind adds to both speeds: the same slowing, 5 m/s faster over the ground
    assert slowest_arrival_s(10_000.0, 90.0, 5.0, 63.0, 0.6) == pytest.approx(45.0 + (10_000.0 - 0.5 * (95.0 + 68.0) * 45.0) / 68.0, abs=1e-9)
    # already at (or below) the floor: distance over ground speed
    assert slowest_arrival_s(6300.0, 60.0, 3.0, 63.0, 0.6) == pytest.approx(100.0, abs=1e-9)
    # a headwind stronger than the floor: never below 1 m/s over the ground
    assert slowest_arrival_s(100.0, 30.0, -40.0, 20.0, 0.6) == pytest.approx(100.0)


def test_pacing_range_of_the_registry_aircraft() -> None:
    """Floor 5 % above the minimum airspeed; top 20 % above cruise, never above the maximum."""
    assert pacing_floor_m_s("t6texan2") == pytest.approx(63.0)
    assert pacing_top_m_s("t6texan2") == pytest.approx(108.0)
    assert pacing_top_m_s("c172p") == pytest.approx(61.68)
    assert pacing_top_m_s("J3Cub") == pytest.approx(43.2)
