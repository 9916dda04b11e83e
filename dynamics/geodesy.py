"""WGS-84 geodesy for avops through geographiclib: geodesic distance/azimuth, direct problem, local offsets.

Everything here delegates the ellipsoid mathematics to `geographiclib.geodesic.Geodesic.WGS84`
(Karney's algorithms, accurate to nanometres), but for the fast approximations at the end, for where a geodesic
per call costs too much: the ellipsoid's local radii over a leg (the simulated autopilot's "reached" and
"pointing at", every navigation update: ~1e-4 over a few km) and a sphere of the mean radius (a report's
distances over every fix: ~0.5 %). The Earth's figure is defined here and nowhere else.

Usage::

    from dynamics.geodesy import GeoPoint, inverse, direct, LocalFrame

    a = GeoPoint(lat_deg=47.0, lon_deg=7.95, alt_m=600.0)
    b = GeoPoint(lat_deg=47.0, lon_deg=8.00, alt_m=400.0)
    g = inverse(a, b)            # Geodesic(distance_m=..., azimuth1_deg=..., azimuth2_deg=...)
    c = direct(a, azimuth_deg=90.0, distance_m=1000.0)   # GeoPoint, altitude kept from `a`
    frame = LocalFrame(a)        # local offsets around `a`
    east_m, north_m, up_m = frame.to_enu(b)
    b2 = frame.from_enu(east_m, north_m, up_m)            # round trip to < 1 µm

Conventions: latitudes/longitudes in degrees (WGS-84), altitudes in metres above mean sea level (not
used by the ellipsoid computations, carried along), azimuths in degrees clockwise from true north
in (-180, 180] as geographiclib returns them (use `heading_deg_0_360` for [0, 360)).

Local frame: `LocalFrame` maps points to and from (east_m, north_m, up_m) on the azimuthal
equidistant projection centred on its origin: the geodesic distance and the azimuth from the
origin are exact, so a point at distance s and azimuth a maps to (s sin a, s cos a). Within the
few tens of kilometres a mission spans this differs from a tangent-plane ENU by < 1e-5 relative,
and distances between two non-origin points are true to the same order (use `inverse` when the
exact distance between two arbitrary points matters). `up_m` is altitude minus the origin's
altitude. NED is (north_m, east_m, -up_m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from geographiclib.geodesic import Geodesic as _Geodesic

from dynamics.errors import DynamicsInputError

#: The WGS-84 ellipsoid solver (Karney). Exposed for callers needing other geographiclib features.
WGS84 = _Geodesic.WGS84

_INVERSE_MASK = _Geodesic.DISTANCE | _Geodesic.AZIMUTH
_DIRECT_MASK = _Geodesic.LATITUDE | _Geodesic.LONGITUDE | _Geodesic.AZIMUTH | _Geodesic.LONG_UNROLL


@dataclass(frozen=True)
class GeoPoint:
    """A position: WGS-84 latitude and longitude in degrees, altitude in metres above mean sea level."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 <= self.lat_deg <= 90.0):
            raise DynamicsInputError(f"lat_deg: expected a latitude in [-90, 90] degrees, found {self.lat_deg!r}")
        if not (math.isfinite(self.lon_deg) and -540.0 <= self.lon_deg <= 540.0):
            raise DynamicsInputError(f"lon_deg: expected a longitude in [-540, 540] degrees, found {self.lon_deg!r}")
        if not math.isfinite(self.alt_m):
            raise DynamicsInputError(f"alt_m: expected a finite altitude in metres, found {self.alt_m!r}")

    def with_alt(self, alt_m: float) -> GeoPoint:
        """The same horizontal position at altitude `alt_m` (metres MSL)."""
        return GeoPoint(self.lat_deg, self.lon_deg, alt_m)


@dataclass(frozen=True)
class Geodesic:
    """The solution of the inverse problem between two points on WGS-84.

    distance_m: geodesic (ellipsoidal surface) distance; azimuth1_deg: azimuth at the first point
    and azimuth2_deg: forward azimuth at the second point, both clockwise from north, (-180, 180].
    """

    distance_m: float
    azimuth1_deg: float
    azimuth2_deg: float


def heading_deg_0_360(azimuth_deg: float) -> float:
    """An azimuth/heading wrapped into [0, 360) degrees."""
    h = math.fmod(azimuth_deg, 360.0)
    return h + 360.0 if h < 0.0 else (0.0 if h == 360.0 else h)


def inverse_deg(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> Geodesic:
    """Inverse geodesic problem on WGS-84 from raw degrees: distance and the two azimuths."""
    r = WGS84.Inverse(lat1_deg, lon1_deg, lat2_deg, lon2_deg, _INVERSE_MASK)
    return Geodesic(distance_m=r["s12"], azimuth1_deg=r["azi1"], azimuth2_deg=r["azi2"])


def inverse(a: GeoPoint, b: GeoPoint) -> Geodesic:
    """Inverse geodesic problem from `a` to `b` (altitudes ignored): distance_m and azimuths in degrees."""
    return inverse_deg(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)


def distance_m(a: GeoPoint, b: GeoPoint) -> float:
    """Geodesic distance in metres from `a` to `b` on the WGS-84 ellipsoid (altitudes ignored)."""
    return inverse(a, b).distance_m


def azimuth_deg(a: GeoPoint, b: GeoPoint) -> float:
    """Initial azimuth in degrees clockwise from north of the geodesic from `a` to `b`, (-180, 180]."""
    return inverse(a, b).azimuth1_deg


def direct_deg(lat_deg: float, lon_deg: float, azimuth_deg: float, distance_m: float) -> tuple[float, float, float]:
    """Direct geodesic problem from raw degrees: (lat2_deg, lon2_deg, azimuth2_deg) after `distance_m`."""
    r = WGS84.Direct(lat_deg, lon_deg, azimuth_deg, distance_m, _DIRECT_MASK)
    return r["lat2"], r["lon2"], r["azi2"]


def direct(start: GeoPoint, azimuth_deg: float, distance_m: float) -> GeoPoint:
    """The point `distance_m` metres from `start` along the geodesic leaving at `azimuth_deg`; altitude kept."""
    lat2, lon2, _ = direct_deg(start.lat_deg, start.lon_deg, azimuth_deg, distance_m)
    return GeoPoint(lat2, lon2, start.alt_m)


class LocalFrame:
    """Local (east_m, north_m, up_m) offsets around an origin: azimuthal equidistant on WGS-84.

    Exact in distance and azimuth from the origin (see the module docstring); `up_m` is altitude
    above the origin's altitude. Cheap enough to call at guidance rate (~20 µs per conversion).
    """

    __slots__ = ("origin",)

    def __init__(self, origin: GeoPoint) -> None:
        self.origin = origin

    def to_enu_deg(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(east_m, north_m) of a raw latitude/longitude in degrees."""
        r = WGS84.Inverse(self.origin.lat_deg, self.origin.lon_deg, lat_deg, lon_deg, _INVERSE_MASK)
        s = r["s12"]
        az = math.radians(r["azi1"])
        return s * math.sin(az), s * math.cos(az)

    def to_enu(self, point: GeoPoint) -> tuple[float, float, float]:
        """(east_m, north_m, up_m) of `point` in this frame."""
        east_m, north_m = self.to_enu_deg(point.lat_deg, point.lon_deg)
        return east_m, north_m, point.alt_m - self.origin.alt_m

    def to_ned(self, point: GeoPoint) -> tuple[float, float, float]:
        """(north_m, east_m, down_m) of `point` in this frame."""
        east_m, north_m, up_m = self.to_enu(point)
        return north_m, east_m, -up_m

    def from_enu(self, east_m: float, north_m: float, up_m: float = 0.0) -> GeoPoint:
        """The point at local offset (east_m, north_m, up_m); inverse of `to_enu`."""
        s = math.hypot(east_m, north_m)
        az_deg = math.degrees(math.atan2(east_m, north_m)) if s > 0.0 else 0.0
        lat2, lon2, _ = direct_deg(self.origin.lat_deg, self.origin.lon_deg, az_deg, s)
        return GeoPoint(lat2, lon2, self.origin.alt_m + up_m)

    def from_ned(self, north_m: float, east_m: float, down_m: float = 0.0) -> GeoPoint:
        """The point at local offset (north_m, east_m, down_m); inverse of `to_ned`."""
        return self.from_enu(east_m, north_m, -down_m)

    def __repr__(self) -> str:
        return f"LocalFrame({self.origin!r})"


# ---- fast approximations (see the module's docstring)

#: WGS-84's semi-major axis and first eccentricity squared: the ellipsoid's local radii of `local_offset_m`
EARTH_A_M = 6378137.0
EARTH_E2 = 6.69437999014e-3
#: The mean Earth radius (IUGG): the sphere of `great_circle_m` and of flat maps a few tens of km wide
MEAN_EARTH_RADIUS_M = 6_371_008.8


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


def flat_bearing_deg(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """True bearing from point 1 to point 2 in [0, 360) degrees (see `local_offset_m`)."""
    n, e = local_offset_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    return math.degrees(math.atan2(e, n)) % 360.0


def great_circle_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Great-circle distance in metres between two points on a sphere of the mean Earth radius (haversine)."""
    p1, p2 = math.radians(lat1_deg), math.radians(lat2_deg)
    dp, dl = p2 - p1, math.radians(lon2_deg - lon1_deg)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * MEAN_EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(a)))
