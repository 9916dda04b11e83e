"""Every start the scenario generator draws trims in JSBSim: its worst corners per aircraft, and seeds 0-59 whole."""

from __future__ import annotations

import pytest

from dynamics.aircraft import aircraft_names, get_aircraft
from dynamics.fdm import Atmosphere, Fdm
from dynamics.geodesy import GeoPoint
from mission import scenario_gen as gen
from mission.scenario import parse_scenario

# the generator's centres lie within 60 deg of the equator and a vehicle at most 15 km + half the 15 km spread
# (22.5 km, 0.2 deg) from it; the rudderless x8's full trim fails far from the equator in a tail wind, where
# Fdm.start_trimmed falls back to the longitudinal trim (seed 46: 59.2 N, 2499 m)
LAT_DEG = 60.2


def _trim(aircraft: str, position: GeoPoint, heading_deg: float, wind_m_s: float, wind_from_deg: float) -> None:
    ac = get_aircraft(aircraft)
    fdm = Fdm(ac.model)
    fdm.set_atmosphere(Atmosphere(wind_m_s, wind_from_deg))
    fdm.start_trimmed(position, heading_deg, ac.cruise_tas_m_s, gear_up=ac.gear_up)  # TrimError fails the test


@pytest.mark.parametrize("name", aircraft_names())
def test_the_generators_corners_trim(name: str) -> None:
    """At the lowest start (150 m over sea-level ground) and the highest (its height limit), 60.2 N and S, the
    strongest wind a scenario with it can have (40 % of its cruise, at most 25 m/s) behind and ahead, 8 headings."""
    ac = get_aircraft(name)
    wind = min(gen.WIND_FRACTION * ac.cruise_tas_m_s, gen.WIND_MAX_M_S)
    for alt in (gen.GROUND_M[0] + gen.GROUND_CLEARANCE_M, gen.height_limit_m(name)):
        for lat in (LAT_DEG, -LAT_DEG):
            for heading in range(0, 360, 45):
                for wind_from in (heading + 180.0, heading):
                    _trim(name, GeoPoint(lat, 170.0, alt), heading, wind, wind_from % 360.0)


def test_every_start_of_seeds_0_to_59_trims() -> None:
    """Each of the 366 vehicles of generated seeds 0-59 trims where and how the scenario starts it (seed 46's x8
    at 2499 m, 59.2 N, heading 258 deg in a 6.3 m/s wind from 66 deg fails the full trim: the fallback's)."""
    starts = 0
    for seed in range(60):
        sc = parse_scenario(gen.generate_scenario(seed))
        env = sc.environment
        for v in sc.vehicles:
            pos = v.position
            _trim(v.aircraft, GeoPoint(pos.lat_deg, pos.lon_deg, pos.alt_m), v.heading_deg, env.wind_speed_m_s,
                  env.wind_from_deg)
            starts += 1
    assert starts == 366
