"""Flat-earth distances and bearings over a leg: good to ~1e-4 over a few km, cheaper than geodesics."""

# The simulated autopilot decides "reached" and "pointing at" with these every navigation update; switching them to
# dynamics.geodesy's local frame would move those decisions (and the MAVLink the vehicle sends) by a little.

from __future__ import annotations

import math

# WGS-84's semi-major axis and first eccentricity squared (the ellipsoid's local radii)
EARTH_A_M = 6378137.0
EARTH_E2 = 6.69437999014e-3


def local_offset_m(lat0_deg: float, lon0_deg: float, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """(north_m, east_m) of a point from a reference, on the WGS-84 ellipsoid's local radii."""
    phi = math.radians(0.5 * (lat0_deg + lat_deg))
    s2 = math.sin(phi) ** 2
    w = math.sqrt(1.0 - EARTH_E2 * s2)
    r_meridian = EARTH_A_M * (1.0 - EARTH_E2) / (w * w * w)
    r_normal = EARTH_A_M / w
    dlon = (lon_deg - lon0_deg + 540.0) % 360.0 - 180.0
    return (math.radians(lat_deg - lat0_deg) * r_meridian, math.radians(dlon) * r_normal * math.cos(phi))


def flat_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Horizontal distance between two points (metres, see `local_offset_m`)."""
    n, e = local_offset_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    return math.hypot(n, e)


def bearing_deg(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """True bearing from point 1 to point 2 in [0, 360) degrees (see `local_offset_m`)."""
    n, e = local_offset_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    return math.degrees(math.atan2(e, n)) % 360.0

