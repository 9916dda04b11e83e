"""Real JSBSim flights of every registered aircraft under dynamics.guidance: holds, legs, loiters, crosswind."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from dynamics.aircraft import aircraft_names, get_aircraft, performance
from dynamics.fdm import Atmosphere, Fdm
from dynamics.geodesy import GeoPoint, direct, distance_m, inverse
from dynamics.guidance import GuidanceTimeout, Pilot, Turn
from dynamics.task_geometry import alt_tolerance_m

pytestmark = pytest.mark.slow

ORIGIN = GeoPoint(47.0, 8.0, 0.0)


@dataclass(frozen=True)
class CalmFlight:
    """Figures of one scripted calm-air flight (see `calm_flight`)."""

    hold_alt_err_m: float
    hold_tas_err_m_s: float
    offset_leg_miss_m: float
    offset_leg_cross_at_end_m: float
    straight_leg_time_s: float
    straight_leg_length_m: float
    loiter_radial_err_min_m: float
    loiter_radial_err_max_m: float
    loiter_360_time_s: float
    loiter_alt_err_m: float


def _fly_calm(name: str) -> CalmFlight:
    ac = get_aircraft(name)
    alt = ac.cruise_alt_m
    fdm = ac.start_fdm(ORIGIN.with_alt(alt), heading_deg=0.0)
    pilot = Pilot(fdm, ac.guidance)

    # 300 s hold from the trimmed state, checked at every guidance update.
    worst = {"alt": 0.0, "tas": 0.0}

    def track_hold(st) -> bool:
        worst["alt"] = max(worst["alt"], abs(st.alt_m - alt))
        worst["tas"] = max(worst["tas"], abs(st.tas_m_s - ac.cruise_tas_m_s))
        return st.time_s >= 300.0 - 1e-9

    pilot.step_until(track_hold, 301.0)

    # A 5 km leg starting here but 60 degrees off the current heading.
    here = fdm.position
    leg_az = math.degrees(fdm.heading_rad) + 60.0
    end = direct(here, leg_az, 5000.0)
    pilot.fly_leg(here, end)
    s = pilot.run_until_leg_done(600.0)
    miss = distance_m(s.position, end)
    cross_at_end = s.cross_track_m

    # Straight on: the next 5 km along the same geodesic, already at speed and on the line.
    far = direct(here, leg_az, 10000.0)
    t_start = s.event_time_s
    pilot.fly_leg(here, far)
    s = pilot.run_until_leg_done(600.0)
    straight_time = s.event_time_s - t_start
    straight_length = inverse(end, far).distance_m

    # Loiter: centre abeam to the right at the loiter radius, settle 90 deg, then measure a 360.
    R = ac.loiter_radius_m
    center = direct(s.position, s.track_deg + 90.0, R)
    pilot.loiter(center, R, Turn.RIGHT)
    pilot.step_until(lambda st: st.loiter_captured, 300.0)
    pilot.run_until_loiter_angle(90.0, 600.0)
    t0 = pilot.status().event_time_s
    radial = [math.inf, -math.inf, 0.0]

    def track_loiter(st) -> None:
        radial[0] = min(radial[0], st.radial_error_m)
        radial[1] = max(radial[1], st.radial_error_m)
        radial[2] = max(radial[2], abs(st.alt_m - alt))

    s = pilot.run_until_loiter_angle(450.0, 600.0, on_update=track_loiter)
    return CalmFlight(
        hold_alt_err_m=worst["alt"],
        hold_tas_err_m_s=worst["tas"],
        offset_leg_miss_m=miss,
        offset_leg_cross_at_end_m=cross_at_end,
        straight_leg_time_s=straight_time,
        straight_leg_length_m=straight_length,
        loiter_radial_err_min_m=radial[0],
        loiter_radial_err_max_m=radial[1],
        loiter_360_time_s=s.event_time_s - t0,
        loiter_alt_err_m=radial[2],
    )


_CALM: dict[str, CalmFlight] = {}


@pytest.fixture(params=aircraft_names())
def calm(request) -> tuple[str, CalmFlight]:
    """One calm-air scripted flight per registered aircraft (flown once, shared by the tests)."""
    name = request.param
    if name not in _CALM:
        _CALM[name] = _fly_calm(name)
    return name, _CALM[name]


def test_trimmed_cruise_holds_altitude_and_airspeed_for_300_s(calm):
    """Trimmed at cruise in calm air, altitude stays within 15 m and airspeed within 2 m/s for 300 s."""
    _, f = calm
    assert f.hold_alt_err_m <= 15.0
    assert f.hold_tas_err_m_s <= 2.0


def test_5_km_leg_passes_within_30_m_of_its_end(calm):
    """A 5 km leg begun 60 degrees off heading crosses its end's abeam line within 30 m of the end."""
    _, f = calm
    assert f.offset_leg_miss_m <= 30.0
    assert abs(f.offset_leg_cross_at_end_m) <= 30.0


def test_straight_leg_time_is_distance_over_true_airspeed(calm):
    """On the line and at speed, a 5 km leg takes distance / TAS within 1% (calm air: ground speed = TAS)."""
    name, f = calm
    expected = f.straight_leg_length_m / get_aircraft(name).cruise_tas_m_s
    assert f.straight_leg_time_s == pytest.approx(expected, rel=0.01)


def test_loiter_holds_its_radius_within_10_percent(calm):
    """After capture the distance to the loiter centre stays within 10% of the radius (and altitude 15 m)."""
    name, f = calm
    R = get_aircraft(name).loiter_radius_m
    assert -0.1 * R <= f.loiter_radial_err_min_m and f.loiter_radial_err_max_m <= 0.1 * R
    assert f.loiter_alt_err_m <= 15.0


def test_loiter_360_takes_2_pi_r_over_v(calm):
    """A captured 360 degree loiter takes 2 pi R / V within 5%, and matches the characterised period."""
    name, f = calm
    ac = get_aircraft(name)
    assert f.loiter_360_time_s == pytest.approx(2.0 * math.pi * ac.loiter_radius_m / ac.cruise_tas_m_s, rel=0.05)
    assert f.loiter_360_time_s == pytest.approx(performance(name).loiter_period_s, rel=0.02)


@pytest.mark.parametrize("name", aircraft_names())
def test_crosswind_leg_cross_track_stays_within_30_m_after_capture(name):
    """With a 10 m/s wind across the leg, started 300 m off it, cross-track stays <= 30 m once captured."""
    ac = get_aircraft(name)
    leg_az = 30.0
    start = ORIGIN.with_alt(ac.cruise_alt_m)
    end = direct(start, leg_az, 8000.0)
    fdm = Fdm(ac.model)
    fdm.set_atmosphere(Atmosphere(wind_speed_m_s=10.0, wind_from_deg=leg_az + 90.0))
    fdm.start_trimmed(direct(start, leg_az - 90.0, 300.0), leg_az, ac.cruise_tas_m_s, gear_up=ac.gear_up)
    pilot = Pilot(fdm, ac.guidance)
    pilot.fly_leg(start, end)
    pilot.step_until(lambda st: abs(st.cross_track_m) <= 10.0, 120.0)  # capture
    worst = [0.0, 0.0]

    def track(st) -> bool:
        worst[0] = max(worst[0], abs(st.cross_track_m))
        worst[1] = max(worst[1], abs(st.alt_m - ac.cruise_alt_m))
        return st.leg_done

    s = pilot.step_until(track, 600.0)
    assert worst[0] <= 30.0
    assert worst[1] <= 15.0
    # Crabbing: the nose points into the wind while the track follows the leg.
    crab = math.remainder(s.heading_deg - s.track_deg, 360.0)
    assert crab == pytest.approx(math.degrees(math.asin(10.0 / ac.cruise_tas_m_s)), abs=2.0)


def test_loiter_in_10_m_s_wind_holds_radius_within_10_percent():
    """A c172p loitering in a 10 m/s wind keeps its radius within 10% over two circles."""
    ac = get_aircraft("c172p")
    fdm = Fdm(ac.model)
    fdm.set_atmosphere(Atmosphere(wind_speed_m_s=10.0, wind_from_deg=200.0))
    fdm.start_trimmed(ORIGIN.with_alt(ac.cruise_alt_m), 0.0, ac.cruise_tas_m_s)
    pilot = Pilot(fdm, ac.guidance)
    R = ac.loiter_radius_m
    pilot.loiter(direct(ORIGIN, 90.0, R), R, "right")
    pilot.step_until(lambda st: st.loiter_captured, 300.0)
    pilot.run_until_loiter_angle(90.0, 300.0)
    errs = []
    pilot.step_until(lambda st: errs.append(st.radial_error_m) or st.loiter_angle_deg >= 810.0, 600.0)
    assert max(abs(e) for e in errs) <= 0.1 * R


def test_climb_and_descent_fly_the_guidance_rates():
    """An altitude change of +200 m then -200 m flies at the spec's climb and sink rates and levels off."""
    ac = get_aircraft("c172p")
    fdm = ac.start_fdm()
    pilot = Pilot(fdm, ac.guidance)
    pilot.hold(alt_m=ac.cruise_alt_m + 200.0)
    s0 = pilot.step(20.0)
    s1 = pilot.step(20.0)
    assert (s1.alt_m - s0.alt_m) / 20.0 == pytest.approx(ac.climb_rate_m_s, rel=0.03)
    s = pilot.step(60.0)
    assert s.alt_m == pytest.approx(ac.cruise_alt_m + 200.0, abs=3.0)
    assert s.tas_m_s == pytest.approx(ac.cruise_tas_m_s, abs=1.0)
    pilot.hold(alt_m=ac.cruise_alt_m)
    s0 = pilot.step(20.0)
    s1 = pilot.step(20.0)
    assert (s0.alt_m - s1.alt_m) / 20.0 == pytest.approx(ac.sink_rate_m_s, rel=0.03)


def test_heading_hold_turns_at_the_bank_limit_and_settles():
    """A 180 degree heading change banks to the limit, not beyond, and settles within 2 degrees."""
    ac = get_aircraft("J3Cub")
    fdm = ac.start_fdm(heading_deg=0.0)
    pilot = Pilot(fdm, ac.guidance)
    pilot.fly_heading(179.0)
    banks = []
    pilot.step_until(lambda st: banks.append(st.roll_deg) or False if st.time_s < 60.0 else True, 61.0)
    assert max(banks) == pytest.approx(ac.bank_limit_deg, abs=1.5)
    s = pilot.step(20.0)
    assert abs(math.remainder(s.heading_deg - 179.0, 360.0)) <= 2.0
    assert abs(s.roll_deg) <= 2.0


def test_step_until_times_out_with_guidance_timeout():
    """A condition that never holds raises GuidanceTimeout after max_duration_s of simulated time."""
    ac = get_aircraft("c172p")
    pilot = Pilot(ac.start_fdm(), ac.guidance)
    with pytest.raises(GuidanceTimeout, match="condition not met within 5 s"):
        pilot.step_until(lambda st: False, 5.0)
    assert pilot.fdm.time_s == pytest.approx(5.0, abs=0.11)


def test_airspeed_commands_are_clamped_to_the_envelope_and_altitude_is_kept():
    """Asking twice the cruise airspeed flies the envelope's maximum level; a third of it flies the
    minimum (never the stall); altitude stays within 5 m throughout."""
    ac = get_aircraft("c172p")
    for demand, expected in ((2.0 * ac.cruise_tas_m_s, ac.max_tas_m_s), (0.3 * ac.cruise_tas_m_s, ac.min_tas_m_s)):
        pilot = Pilot(ac.start_fdm(), ac.guidance)
        pilot.hold(airspeed_m_s=demand)
        assert pilot.status().airspeed_cmd_m_s == expected
        worst = [0.0]
        s = pilot.step_until(lambda st: worst.__setitem__(0, max(worst[0], abs(st.alt_m - ac.cruise_alt_m))) or st.time_s >= 120.0, 121.0)
        assert s.tas_m_s == pytest.approx(expected, abs=0.5)
        assert worst[0] <= 5.0


def test_unreachable_speed_on_full_power_holds_height():
    """With the envelope opened beyond what the engine gives, full power in level flight keeps the
    height (pitch on height alone) and the airspeed settles where power meets drag."""
    import dataclasses

    ac = get_aircraft("J3Cub")
    pilot = Pilot(ac.start_fdm(), dataclasses.replace(ac.guidance, max_airspeed_m_s=200.0))
    pilot.hold(airspeed_m_s=100.0)
    s = pilot.step(180.0)
    assert pilot.fdm.throttle_norm == 1.0
    assert s.alt_m == pytest.approx(ac.cruise_alt_m, abs=5.0)
    assert ac.cruise_tas_m_s + 5.0 < s.tas_m_s < 60.0


@pytest.mark.parametrize("name", aircraft_names())
def test_light_turbulence_leg_stays_on_track(name):
    """In light turbulence (seeded) with a 5 m/s wind, an 8 km leg keeps cross-track <= 30 m and
    altitude within 40 m; the leg is still done (turbulence perturbs, the guidance recovers)."""
    ac = get_aircraft(name)
    start = ORIGIN.with_alt(ac.cruise_alt_m)
    fdm = Fdm(ac.model)
    fdm.set_atmosphere(Atmosphere(wind_speed_m_s=5.0, wind_from_deg=120.0, turbulence="light", seed=1))
    fdm.start_trimmed(start, 30.0, ac.cruise_tas_m_s, gear_up=ac.gear_up)
    pilot = Pilot(fdm, ac.guidance)
    pilot.fly_leg(start, direct(start, 30.0, 8000.0))
    worst = [0.0, 0.0]

    def track(st) -> None:
        worst[0] = max(worst[0], abs(st.cross_track_m))
        worst[1] = max(worst[1], abs(st.alt_m - ac.cruise_alt_m))

    s = pilot.run_until_leg_done(600.0, on_update=track)
    assert s.leg_done
    # The x8 (3.4 kg, 4.5 kg/m2 of wing, no rudder, 18 m/s) is thrown furthest sideways. In height it
    # holds the light-turbulence tolerance like the others: on idle in an updraft the guidance puts the
    # surplus energy into airspeed, not height (before it did, the x8 ballooned 103 m on this seed).
    assert worst[0] <= (35.0 if name == "x8" else 30.0)
    assert worst[1] <= 40.0
    assert worst[0] > 1.0  # the turbulence is really there


@pytest.mark.parametrize("name", ["x8", "J3Cub"])
def test_moderate_turbulence_descent_turn_climb_keeps_the_task_height(name):
    """Moderate turbulence (seed 1) and a wind of 40 % of cruise: legs through waypoints (5.7 km x8,
    10.4 km J3Cub: the height change ends at least 1 km before the waypoint), a 300 m descent, a 90 deg
    turn, a 300 m climb, a turn and a level leg. In the last km before each waypoint the altitude stays
    within the moderate tolerance of the command (100 m; flown: x8 5 m, J3Cub 49 m), and the airspeed
    within the envelope plus the gusts (4 m/s). The x8, gliding on idle in updrafts, and the J3Cub, on
    full power in downdrafts, trade airspeed for height; when they held airspeed instead they were 246 m
    above (x8) and 234 m below (J3Cub) on this seed, the x8 down to 8.5 m/s."""
    ac = get_aircraft(name)
    v = ac.cruise_tas_m_s
    leg_m = 1.3 * 300.0 / min(ac.climb_rate_m_s, ac.sink_rate_m_s) * v + 1000.0  # the change ends >= 1 km early
    start = ORIGIN.with_alt(1300.0)
    fdm = Fdm(ac.model)
    fdm.set_atmosphere(Atmosphere(wind_speed_m_s=0.4 * v, wind_from_deg=48.0, turbulence="moderate", seed=1))
    fdm.start_trimmed(start, 90.0, v, gear_up=ac.gear_up)
    pilot = Pilot(fdm, ac.guidance)
    w1 = direct(start, 90.0, leg_m)
    w2 = direct(w1, 0.0, leg_m)
    w3 = direct(w2, 90.0, leg_m)
    worst = {"alt": 0.0, "tas_lo": math.inf, "tas_hi": 0.0}
    for a, b, alt in ((start, w1, 1000.0), (w1, w2, 1300.0), (w2, w3, 1300.0)):

        def track(st, b=b, alt=alt) -> None:
            if distance_m(st.position, b) <= 1000.0:
                worst["alt"] = max(worst["alt"], abs(st.alt_m - alt))
            worst["tas_lo"] = min(worst["tas_lo"], st.tas_m_s)
            worst["tas_hi"] = max(worst["tas_hi"], st.tas_m_s)

        pilot.fly_leg(a, b, alt_m=alt, airspeed_m_s=v)
        assert pilot.run_until_leg_done(4.0 * leg_m / v, on_update=track).leg_done
    assert worst["alt"] <= alt_tolerance_m("moderate")
    assert ac.min_tas_m_s - 4.0 <= worst["tas_lo"] and worst["tas_hi"] <= ac.max_tas_m_s + 4.0
