"""Geodesy through dynamics.geodesy against published WGS-84 reference values (Karney's GeodTest set)."""

from __future__ import annotations

import math

import pytest

from dynamics.errors import DynamicsInputError
from dynamics.geodesy import GeoPoint, LocalFrame, direct, direct_deg, distance_m, heading_deg_0_360, inverse

# Lines of Karney's GeodTest.dat (WGS-84, computed in high precision), typed in:
# lat1 lon1 azi1 lat2 lon2 azi2 s12 (degrees, metres).
GEODTEST = [
    (35.60777, -139.44815, 111.098748429560326, -11.17491, -69.95921, 129.289270889708762, 8935244.5604818305),
    (55.52454, 106.05087, 22.020059880982801, 77.03196, 197.18234, 109.112041110671519, 4105086.1713924406),
    (-21.97856, 142.59065, -32.44456876433189, 41.84138, 98.56635, -41.84359951440466, 8394328.894657671),
    (-66.99028, 112.2363, 173.73491240878403, -12.70631, 285.90344, 2.512956620913668, 11150344.2312080241),
    (-50.56724, -16.30485, -105.439679907590164, -33.56571, -94.97412, -47.348547835650331, 6455670.5118668696),
]


def _azimuth_error_m(azimuth_a_deg: float, azimuth_b_deg: float, distance_m_: float) -> float:
    """Lateral displacement (m) at `distance_m_` caused by an azimuth difference."""
    d = math.remainder(azimuth_a_deg - azimuth_b_deg, 360.0)
    return abs(math.radians(d)) * distance_m_


@pytest.mark.parametrize("line", GEODTEST)
def test_inverse_matches_geodtest_to_1_mm(line):
    """Inverse distance and both azimuths agree with GeodTest to 1 mm (azimuths as displacement at s12)."""
    lat1, lon1, azi1, lat2, lon2, azi2, s12 = line
    g = inverse(GeoPoint(lat1, lon1), GeoPoint(lat2, math.remainder(lon2, 360.0)))
    assert abs(g.distance_m - s12) < 1e-3
    assert _azimuth_error_m(g.azimuth1_deg, azi1, s12) < 1e-3
    assert _azimuth_error_m(g.azimuth2_deg, azi2, s12) < 1e-3


@pytest.mark.parametrize("line", GEODTEST)
def test_direct_matches_geodtest_to_1_mm(line):
    """Direct from (lat1, lon1, azi1, s12) lands within 1 mm of GeodTest's (lat2, lon2)."""
    lat1, lon1, azi1, lat2, lon2, _azi2, s12 = line
    end = direct(GeoPoint(lat1, lon1), azi1, s12)
    assert distance_m(end, GeoPoint(lat2, math.remainder(lon2, 360.0))) < 1e-3


def test_published_wellington_salamanca_and_perth_examples():
    """GeographicLib's documented examples: Wellington-Salamanca 19959679.267 m; 20000 km SW of Perth."""
    assert distance_m(GeoPoint(-41.32, 174.81), GeoPoint(40.96, -5.50)) == pytest.approx(19959679.267, abs=1e-3)
    lat2, lon2, _ = direct_deg(-32.06, 115.74, 225.0, 20000e3)
    assert lat2 == pytest.approx(32.11195529, abs=1e-8)
    assert lon2 == pytest.approx(-63.95925278, abs=1e-8)


def test_local_frame_distance_and_azimuth_from_origin_are_exact_and_round_trip():
    """A point 3 km at azimuth 30 deg maps to (3000 sin 30, 3000 cos 30) and back to within 1 µm."""
    origin = GeoPoint(47.0, 7.95, 600.0)
    p = direct(origin, 30.0, 3000.0).with_alt(750.0)
    frame = LocalFrame(origin)
    e, n, u = frame.to_enu(p)
    assert e == pytest.approx(1500.0, abs=1e-6)
    assert n == pytest.approx(3000.0 * math.cos(math.radians(30.0)), abs=1e-6)
    assert u == pytest.approx(150.0)
    assert frame.to_ned(p) == pytest.approx((n, e, -u))
    back = frame.from_enu(e, n, u)
    assert distance_m(back, p) < 1e-6 and back.alt_m == pytest.approx(750.0)
    assert distance_m(frame.from_ned(n, e, -u), p) < 1e-6


def test_heading_wrap_and_bad_latitude():
    """Azimuths wrap into [0, 360); a latitude of 91 degrees is rejected naming the field."""
    assert heading_deg_0_360(-90.0) == 270.0 and heading_deg_0_360(360.0) == 0.0 and heading_deg_0_360(725.0) == 5.0
    with pytest.raises(DynamicsInputError, match=r"lat_deg: expected a latitude in \[-90, 90\] degrees, found 91"):
        GeoPoint(91.0, 0.0)
