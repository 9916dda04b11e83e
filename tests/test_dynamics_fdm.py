"""The JSBSim wrapper dynamics.fdm: quiet loading, trimmed starts, SI properties, wind and seeded turbulence."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import pytest

from dynamics.errors import DynamicsInputError
from dynamics.fdm import FT_M, KT_M_S, Atmosphere, Fdm, FdmError, GuidanceSample, TrimError, Turbulence, bundled_aircraft
from dynamics.geodesy import GeoPoint

START = GeoPoint(47.0, 8.0, 1000.0)


def test_load_and_failed_trim_print_nothing_on_stdout_or_stderr():
    """JSBSim's console output (model load, a failed trim) is captured, so a process using Fdm stays silent."""
    code = (
        "from dynamics.fdm import Fdm, TrimError\n"
        "from dynamics.geodesy import GeoPoint\n"
        "f = Fdm('c172p')\n"
        "f.start_trimmed(GeoPoint(47.0, 8.0, 1000.0), 90.0, 51.4)\n"
        "Fdm('p51d')\n"  # its load writes 24 lines of warnings to C++ stdout
        "g = Fdm('c310')\n"
        "try:\n"
        "    g.start_trimmed(GeoPoint(47.0, 8.0, 300.0), 90.0, 30.0, gear_up=True)\n"
        "except TrimError:\n"
        "    pass\n"
        "else:\n"
        "    raise SystemExit('c310 trimmed at 30 m/s?')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "" and out.stderr == ""


def test_trim_failure_is_a_trim_error_naming_the_condition():
    """A flight condition JSBSim cannot trim raises TrimError (exit code 1) saying what was asked."""
    f = Fdm("c310")
    with pytest.raises(TrimError, match=r"c310: JSBSim cannot trim at 300 m, 30.0 m/s true airspeed, heading 90 deg \(gear up\)") as exc:
        f.start_trimmed(GeoPoint(47.0, 8.0, 300.0), 90.0, 30.0, gear_up=True)
    assert exc.value.exit_code == 1


def test_unknown_model_answers_with_did_you_mean():
    """A model name that is not bundled raises DynamicsInputError suggesting the close names."""
    with pytest.raises(DynamicsInputError, match=r"no bundled JSBSim model 'c17p'; did you mean 'c172p'"):
        Fdm("c17p")
    assert {"c172p", "J3Cub", "t6texan2", "c310"} <= set(bundled_aircraft())


def test_trimmed_start_puts_the_aircraft_where_asked_in_si_units():
    """After a trimmed start position, altitude, heading and true airspeed read back in SI; engines run."""
    f = Fdm("c172p")
    f.start_trimmed(START, 45.0, 51.4)
    s = f.state()
    assert (s.lat_deg, s.lon_deg) == pytest.approx((47.0, 8.0), abs=1e-9)
    assert s.alt_m == pytest.approx(1000.0, abs=1e-3)
    assert s.heading_deg == pytest.approx(45.0, abs=1e-6)
    assert s.tas_m_s == pytest.approx(51.4, abs=1e-6)
    assert f.get_raw("velocities/vt-fps") * FT_M == pytest.approx(51.4, abs=1e-6)
    assert f.get_raw("ic/vt-kts") * KT_M_S == pytest.approx(51.4, abs=1e-6)
    assert f.get_raw("propulsion/engine/set-running") == 1.0
    assert s.fuel_flow_kg_s > 0.0 and s.fuel_kg > 0.0
    f.step(120)
    assert f.time_s == pytest.approx(1.0)
    assert f.alt_m == pytest.approx(1000.0, abs=1.0)  # trimmed: nothing moves in a second


def test_the_guidance_sample_reads_what_the_typed_properties_read():
    """Fdm.guidance_sample (a frozen GuidanceSample, units in its field names) holds exactly the values the SI
    properties of the same name read, in a turn with the wind on: no field read from the wrong node or scale."""
    f = Fdm("c172p")
    f.set_atmosphere(Atmosphere(6.0, 250.0))
    f.start_trimmed(START, 45.0, 51.4)
    f.apply_controls(0.3, -0.05, 0.1, 0.9)
    f.step(240)
    s = f.guidance_sample()
    assert s == GuidanceSample(
        time_s=f.time_s, alt_m=f.alt_m, climb_rate_m_s=f.climb_rate_m_s, tas_m_s=f.tas_m_s,
        velocity_north_m_s=f.velocity_north_m_s, velocity_east_m_s=f.velocity_east_m_s, roll_rad=f.roll_rad,
        pitch_rad=f.pitch_rad, roll_rate_rad_s=f.roll_rate_rad_s, pitch_rate_rad_s=f.pitch_rate_rad_s,
        yaw_rate_rad_s=f.yaw_rate_rad_s, beta_rad=f.beta_rad, heading_rad=f.heading_rad)
    assert abs(s.roll_rad) > 0.1 and abs(s.roll_rate_rad_s) > 0.0 and s.climb_rate_m_s != 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.alt_m = 0.0  # type: ignore[misc]


def test_controls_clamp_to_their_ranges():
    """Control inputs outside their ranges are clamped (aileron to [-1, 1], throttle to [0, 1] on every engine)."""
    f = Fdm("c310")
    f.aileron_norm = 3.0
    f.throttle_norm = -2.0
    assert f.aileron_norm == 1.0 and f.throttle_norm == 0.0
    f.apply_controls(-5.0, 0.25, 0.0, 7.0)
    assert f.aileron_norm == -1.0 and f.elevator_norm == 0.25
    assert f.n_engines == 2 and f.get_raw("fcs/throttle-cmd-norm[1]") == 1.0


def test_wind_from_the_west_pushes_east_at_its_speed():
    """A 10 m/s wind FROM 270 deg is +10 m/s east in JSBSim; flying north, the ground track drifts east."""
    atm = Atmosphere(wind_speed_m_s=10.0, wind_from_deg=270.0)
    assert (atm.wind_north_m_s, atm.wind_east_m_s) == pytest.approx((0.0, 10.0), abs=1e-12)
    f = Fdm("c172p")
    f.set_atmosphere(atm)
    f.start_trimmed(START, 0.0, 51.4)
    assert f.get_raw("atmosphere/wind-east-fps") * FT_M == pytest.approx(10.0)
    f.step(60)
    s = f.state()
    assert s.velocity_east_m_s == pytest.approx(10.0, abs=0.2)
    assert s.velocity_north_m_s == pytest.approx(51.4, abs=0.3)


def _turbulent_trace(seed: int) -> list[float]:
    f = Fdm("c172p")
    f.set_atmosphere(Atmosphere(turbulence=Turbulence.LIGHT, seed=seed))
    f.start_trimmed(START, 0.0, 51.4)
    trace = []
    for _ in range(10):
        f.step(60)
        trace.append(f.get_raw("atmosphere/turb-down-fps"))
    return trace


def test_turbulence_is_seeded():
    """The same seed reproduces the turbulence exactly; another seed gives another draw; none gives none."""
    a, b, c = _turbulent_trace(1), _turbulent_trace(1), _turbulent_trace(2)
    assert a == b
    assert a != c
    assert max(abs(x) for x in a) > 0.1
    f = Fdm("c172p")
    f.start_trimmed(START, 0.0, 51.4)
    f.step(600)
    assert f.get_raw("atmosphere/turb-down-fps") == 0.0


def test_bad_atmosphere_and_inputs_name_the_field():
    """Negative wind, an unknown turbulence and a zero airspeed are DynamicsInputErrors naming the field."""
    with pytest.raises(DynamicsInputError, match=r"wind_speed_m_s: expected a finite speed >= 0, found -1"):
        Atmosphere(wind_speed_m_s=-1.0)
    with pytest.raises(DynamicsInputError, match=r"turbulence: expected one of \['none', 'light', 'moderate'\], found 'severe'"):
        Atmosphere(turbulence="severe")
    assert Atmosphere(turbulence="Light").turbulence is Turbulence.LIGHT
    with pytest.raises(DynamicsInputError, match="airspeed_m_s: expected a positive speed"):
        Fdm("c172p").start_trimmed(START, 0.0, 0.0)
    with pytest.raises(FdmError, match="no property 'no/such-thing'"):
        Fdm("c172p").get_raw("no/such-thing")


def test_hitting_the_ground_raises():
    """Diving into the ground ends the step with FdmError instead of flying on below sea level."""
    f = Fdm("c172p")
    f.start_trimmed(GeoPoint(47.0, 8.0, 60.0), 0.0, 51.4)
    f.elevator_norm = 1.0  # full nose down
    f.throttle_norm = 1.0
    with pytest.raises(FdmError, match="reached the ground"):
        for _ in range(60):
            f.step(60)
    assert math.isfinite(f.time_s)
