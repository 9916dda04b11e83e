"""avops' own JSBSim models (dynamics/models): listed and loaded beside the wheel's, shipped, trimmed, their thrust as published."""

from __future__ import annotations

import fnmatch
import math
import tomllib
from pathlib import Path

import pytest

from dynamics.fdm import FT_M, OWN_MODELS_DIR, Fdm, bundled_aircraft
from dynamics.geodesy import GeoPoint

N_PER_LBF = 4.4482216152605
KG_M3_PER_SLUG_FT3 = 515.3788184
ROOT = Path(__file__).resolve().parents[1]


def test_own_models_are_listed_and_shipped_as_package_data():
    """Every file of dynamics/models matches the dynamics package-data globs of pyproject.toml."""
    assert {"aerosonde", "x8"} <= set(bundled_aircraft())
    globs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["dynamics"]
    files = [p.relative_to(ROOT / "dynamics").as_posix() for p in Path(OWN_MODELS_DIR).rglob("*") if p.is_file()]
    assert len(files) == 4
    assert all(any(fnmatch.fnmatch(f, g) for g in globs) for f in files), files


def _mclain_thrust_n(rho: float, va: float, throttle: float) -> float:
    """McLain's Aerosonde motor and propeller (Beard & McLain's revised parameters), steady state, in N."""
    d, kq, r, i0, cq, ct = 0.508, 60.0 / (2 * math.pi * 145.0), 0.042, 1.5, (0.005230, 0.004970, -0.01664), (0.09357, -0.06044, -0.1079)
    a = rho * d**5 * cq[0] / (2 * math.pi) ** 2
    b = rho * d**4 * cq[1] * va / (2 * math.pi) + kq * kq / r
    c = rho * d**3 * cq[2] * va**2 - kq * 44.4 * throttle / r + kq * i0
    omega = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    return rho * d**4 * ct[0] * omega**2 / (2 * math.pi) ** 2 + rho * d**3 * ct[1] * va * omega / (2 * math.pi) + rho * d**2 * ct[2] * va**2


def _x8_thrust_n(rho: float, va: float, throttle: float) -> float:
    """Gryte et al.'s X8 thrust: 1/2 rho S_prop C_prop V_d (V_d - Va), V_d = Va + throttle (k_motor - Va)."""
    vd = va + throttle * (40.0 - va)
    return 0.5 * rho * 0.1018 * vd * (vd - va)


@pytest.mark.parametrize(("name", "tas_m_s", "thrust"), [("aerosonde", 25.0, _mclain_thrust_n), ("x8", 18.0, _x8_thrust_n)])
def test_trims_at_cruise_with_the_published_thrust(name, tas_m_s, thrust):
    """Trimmed level at cruise (1000 m), the thrust JSBSim applies is the published propulsion model's at
    the trimmed throttle and the air's density and speed (to 1e-5: the file's constants have six digits),
    and it balances the drag."""
    fdm = Fdm(name)
    fdm.start_trimmed(GeoPoint(47.0, 8.0, 1000.0), 90.0, tas_m_s)
    assert fdm.tas_m_s == pytest.approx(tas_m_s, abs=0.01)
    assert abs(fdm.climb_rate_m_s) < 0.01 and 0.05 < fdm.throttle_norm < 0.95
    rho = fdm.get_raw("atmosphere/rho-slugs_ft3") * KG_M3_PER_SLUG_FT3
    applied = fdm.get_raw("forces/fbx-external-lbs") * N_PER_LBF
    assert applied == pytest.approx(thrust(rho, fdm.get_raw("velocities/vt-fps") * FT_M, fdm.throttle_norm), rel=1e-5)
    drag = fdm.get_raw("forces/fwx-aero-lbs") * N_PER_LBF
    assert applied * math.cos(fdm.alpha_rad) == pytest.approx(abs(drag), rel=0.02)


def test_x8_far_north_in_a_tail_wind_trims_longitudinally_and_holds_level():
    """Generated seed 46's x8 start (59.2 N, 2499 m, heading 258, 6.3 m/s from 66: a tail wind): JSBSim's full trim
    fails (no rudder to null the yaw acceleration it meets), the longitudinal one gives the level flight asked for,
    and the guidance holds it: 120 s within 1 m of its height and 0.5 m/s of its airspeed, on its heading."""
    from dynamics.aircraft import get_aircraft
    from dynamics.fdm import Atmosphere
    from dynamics.guidance import Pilot

    ac = get_aircraft("x8")
    start = GeoPoint(59.2320879, 73.7289023, 2498.9)
    fdm = Fdm("x8")
    fdm.set_atmosphere(Atmosphere(6.3, 66.1))
    fdm.start_trimmed(start, 257.9, ac.cruise_tas_m_s)
    assert fdm.tas_m_s == pytest.approx(ac.cruise_tas_m_s, abs=0.01)
    assert abs(fdm.climb_rate_m_s) < 0.01 and abs(math.degrees(fdm.beta_rad)) < 0.5
    pilot = Pilot(fdm, ac.guidance)
    worst = {"alt": 0.0, "tas": 0.0}

    def track(st) -> bool:
        worst["alt"] = max(worst["alt"], abs(st.alt_m - start.alt_m))
        worst["tas"] = max(worst["tas"], abs(st.tas_m_s - ac.cruise_tas_m_s))
        return st.time_s >= 120.0 - 1e-9

    pilot.step_until(track, 121.0)
    assert worst["alt"] < 1.0 and worst["tas"] < 0.5, worst
    assert abs((math.degrees(fdm.heading_rad) - 257.9 + 180.0) % 360.0 - 180.0) < 2.0
