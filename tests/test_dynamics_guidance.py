"""dynamics.guidance's interface: spec validation, commands' input errors, status fields per mode, event times."""

from __future__ import annotations

import math

import pytest

from dynamics.aircraft import get_aircraft
from dynamics.errors import DynamicsInputError
from dynamics.geodesy import direct, distance_m
from dynamics.guidance import GuidanceSpec, Mode, Pilot, Turn


@pytest.fixture
def pilot() -> Pilot:
    ac = get_aircraft("c172p")
    return Pilot(ac.start_fdm(heading_deg=0.0), ac.guidance)


def test_spec_rejects_bad_limits_naming_the_field():
    """Non-positive limits, a 75 degree bank and an inverted airspeed envelope are refused by name."""
    with pytest.raises(DynamicsInputError, match="bank_limit_deg: expected a positive number, found 0"):
        GuidanceSpec(bank_limit_deg=0.0)
    with pytest.raises(DynamicsInputError, match="bank_limit_deg: expected < 75 degrees, found 80"):
        GuidanceSpec(bank_limit_deg=80.0)
    with pytest.raises(DynamicsInputError, match="rate_hz: expected a positive number"):
        GuidanceSpec(rate_hz=-1.0)
    with pytest.raises(DynamicsInputError, match="expected 0 <= min < max, found 50.0, 40.0"):
        GuidanceSpec(min_airspeed_m_s=50.0, max_airspeed_m_s=40.0)


def test_turn_parse_accepts_names_and_rejects_others():
    """'right'/'cw'/'clockwise' and 'left'/'ccw' parse; anything else names the choices."""
    assert Turn.parse("CW") is Turn.RIGHT and Turn.parse("clockwise") is Turn.RIGHT
    assert Turn.parse("left") is Turn.LEFT and Turn.parse(Turn.LEFT) is Turn.LEFT
    with pytest.raises(DynamicsInputError, match="turn: expected 'right' .* found 'up'"):
        Turn.parse("up")


def test_commands_reject_bad_input(pilot):
    """A zero-length leg, a negative radius, a NaN altitude and a wrong-mode run are input errors."""
    here = pilot.fdm.position
    with pytest.raises(DynamicsInputError, match="fly_leg: expected end at least 1 m from start"):
        pilot.fly_leg(here, here)
    with pytest.raises(DynamicsInputError, match="radius_m: expected a positive radius, found -5"):
        pilot.loiter(here, -5.0)
    with pytest.raises(DynamicsInputError, match="alt_m: expected a finite altitude"):
        pilot.hold(alt_m=math.nan)
    with pytest.raises(DynamicsInputError, match="run_until_leg_done: expected mode 'leg', found 'heading'"):
        pilot.run_until_leg_done(10.0)
    with pytest.raises(DynamicsInputError, match="run_until_loiter_angle: expected mode 'loiter', found 'heading'"):
        pilot.run_until_loiter_angle(90.0, 10.0)


def test_status_reports_the_mode_fields_only(pilot):
    """Leg fields are NaN outside a leg and loiter fields are neutral outside a loiter."""
    s = pilot.status()
    assert s.mode is Mode.HEADING and math.isnan(s.cross_track_m) and math.isnan(s.radial_error_m)
    here = pilot.fdm.position
    pilot.fly_leg(None, direct(here, 0.0, 2000.0))
    s = pilot.step(1.0)
    assert s.mode is Mode.LEG and s.leg_length_m == pytest.approx(2000.0, abs=1e-6)
    assert s.along_track_m == pytest.approx(s.tas_m_s * 1.0, rel=0.05) and abs(s.cross_track_m) < 0.5
    assert math.isnan(s.radial_error_m) and s.loiter_angle_deg == 0.0
    pilot.loiter(direct(pilot.fdm.position, 90.0, 700.0), 700.0, "right")
    s = pilot.step(0.1)
    assert s.mode is Mode.LOITER and s.radial_error_m == pytest.approx(0.0, abs=60.0) and math.isnan(s.cross_track_m)


def test_leg_event_time_is_interpolated_between_updates(pilot):
    """The leg's crossing time lies within the last guidance period, where the aircraft is at the end."""
    here = pilot.fdm.position
    end = direct(here, 0.0, 1500.0)
    pilot.fly_leg(here, end)
    s = pilot.run_until_leg_done(120.0)
    period = 1.0 / pilot.spec.rate_hz
    assert s.time_s - period - 1e-9 <= s.event_time_s <= s.time_s
    # Back-propagate from the status position at the ground speed: lands on the end within 1 m.
    overshoot_m = (s.time_s - s.event_time_s) * s.ground_speed_m_s
    assert distance_m(s.position, end) == pytest.approx(overshoot_m, abs=1.0)
