"""The aircraft registry: names, operating points, characterised performance data and its cache, `avops aircraft`."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import pytest

import dynamics.aircraft as aircraft_mod
from dynamics.aircraft import (
    DATA_PATH,
    Performance,
    aircraft_names,
    characterise,
    get_aircraft,
    performance,
)
from dynamics.errors import DynamicsInputError
from dynamics.fdm import GRAVITY_M_S2, JSBSIM_VERSION


def test_registry_has_three_clearly_different_aircraft():
    """At least three aircraft whose cruise airspeeds differ by more than 30% from one to the next."""
    names = aircraft_names()
    assert len(names) >= 3
    speeds = sorted(get_aircraft(n).cruise_tas_m_s for n in names)
    assert all(b > 1.3 * a for a, b in zip(speeds, speeds[1:]))


@pytest.mark.parametrize(
    ("name", "suggestion"), [("c172", "'c172p'"), ("j3cub", "'J3Cub'"), ("texan", "'t6texan2'")]
)
def test_wrong_name_lists_the_registry_and_suggests(name, suggestion):
    """A wrong aircraft name raises DynamicsInputError (exit 2) with the list and 'did you mean'."""
    with pytest.raises(DynamicsInputError) as exc:
        get_aircraft(name)
    msg = str(exc.value)
    assert msg.startswith(f"aircraft: expected one of {', '.join(aircraft_names())}, found {name!r}")
    assert f"did you mean {suggestion}" in msg
    assert exc.value.exit_code == 2


def test_no_suggestion_for_a_name_far_from_all():
    """A name resembling nothing gets the list but no 'did you mean'."""
    with pytest.raises(DynamicsInputError, match=r"found 'zzzzzzzz'$"):
        get_aircraft("zzzzzzzz")


@pytest.mark.parametrize("name", aircraft_names())
def test_committed_data_is_fresh_for_this_jsbsim(name):
    """The committed data has every aircraft for this JSBSim version with the current operating-point digest
    (a fresh clone never pays for characterisation)."""
    data = json.loads(DATA_PATH.read_text())
    rec = data["performance"][JSBSIM_VERSION][name]
    assert rec["digest"] == get_aircraft(name).digest()
    assert Performance.from_json(rec).aircraft == name


@pytest.mark.slow
@pytest.mark.parametrize("name", aircraft_names())
def test_characterisation_reproduces_the_committed_figures(name):
    """Characterising again in JSBSim gives the committed figures (the runs are deterministic)."""
    fresh = characterise(name).to_json()
    committed = json.loads(DATA_PATH.read_text())["performance"][JSBSIM_VERSION][name]
    for key, value in committed.items():
        if key == "characterisation_wall_s":
            continue
        if isinstance(value, float):
            assert fresh[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
        else:
            assert fresh[key] == value, key


@pytest.mark.parametrize("name", aircraft_names())
def test_characterised_figures_agree_with_flight_mechanics(name):
    """Turn radius is TAS / rate and close to V^2 / (g tan(bank)); loiter period 2 pi R / V; rates as demanded."""
    ac = get_aircraft(name)
    p = performance(name)
    assert p.cruise_tas_m_s == pytest.approx(ac.cruise_tas_m_s, abs=0.05)
    assert p.turn_radius_m == pytest.approx(p.cruise_tas_m_s / math.radians(p.turn_rate_deg_s), rel=0.01)
    ideal = ac.cruise_tas_m_s**2 / (GRAVITY_M_S2 * math.tan(math.radians(ac.bank_limit_deg)))
    # The x8 (a flying wing) has no rudder: it turns with 2.4 deg of sideslip, whose side force widens
    # the turn by 6.6 % over the coordinated V^2 / (g tan(bank)).
    assert p.turn_radius_m == pytest.approx(ideal, rel=0.07 if name == "x8" else 0.05)
    assert p.loiter_period_s == pytest.approx(2 * math.pi * ac.loiter_radius_m / ac.cruise_tas_m_s, rel=0.02)
    assert p.climb_rate_m_s == pytest.approx(ac.climb_rate_m_s, rel=0.02)
    assert p.sink_rate_m_s == pytest.approx(ac.sink_rate_m_s, rel=0.02)
    assert p.max_climb_rate_m_s >= p.climb_rate_m_s
    if p.fuel_kg > 0.0:
        assert p.fuel_flow_kg_s > 0 and p.endurance_s == pytest.approx(p.fuel_kg / p.fuel_flow_kg_s)
    else:  # electric (aerosonde, x8): no fuel modelled, so no endurance of its own (0: unlimited)
        assert p.fuel_flow_kg_s == 0.0 and p.endurance_s == 0.0 and ac.name in ("aerosonde", "x8")
    # The loiter radius leaves room to hold it in 10 m/s of wind within the bank limit.
    assert (ac.cruise_tas_m_s + 10.0) ** 2 / (GRAVITY_M_S2 * ac.loiter_radius_m) < math.tan(math.radians(ac.bank_limit_deg))


@pytest.mark.slow
def test_missing_jsbsim_version_is_characterised_once_and_cached(tmp_path, monkeypatch):
    """For a JSBSim version without committed data, performance() characterises, writes the user cache,
    and a later process-fresh lookup reads the cache instead of flying again."""
    monkeypatch.setenv("AVOPS_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(aircraft_mod, "JSBSIM_VERSION", "0.0.0-test")
    monkeypatch.setattr(aircraft_mod, "_MEMO", {})
    calls = []
    real = aircraft_mod.characterise

    def counting(name):
        calls.append(name)
        return dataclasses.replace(real(name), jsbsim_version="0.0.0-test")

    monkeypatch.setattr(aircraft_mod, "characterise", counting)
    first = performance("J3Cub")
    assert calls == ["J3Cub"]
    cached = json.loads((tmp_path / "aircraft_data.json").read_text())
    assert cached["performance"]["0.0.0-test"]["J3Cub"]["loiter_period_s"] == pytest.approx(first.loiter_period_s, abs=1e-5)
    monkeypatch.setattr(aircraft_mod, "_MEMO", {})
    second = performance("J3Cub")
    assert calls == ["J3Cub"]  # read from the cache, not flown again
    assert second.turn_radius_m == pytest.approx(first.turn_radius_m, abs=1e-5)


def test_stale_digest_is_not_used(tmp_path, monkeypatch):
    """Data whose digest does not match the operating point is ignored (looked up as missing)."""
    rec = performance("c172p").to_json() | {"digest": "0000000000000000"}
    path = tmp_path / "data.json"
    path.write_text(json.dumps({"format": 1, "performance": {JSBSIM_VERSION: {"c172p": rec}}}))
    assert aircraft_mod._lookup(path, get_aircraft("c172p")) is None
    path.write_text("{not json")
    with pytest.raises(DynamicsInputError, match="expected aircraft performance JSON"):
        aircraft_mod._lookup(path, get_aircraft("c172p"))


def test_cli_lists_the_registry_and_rejects_a_wrong_name():
    """`avops aircraft` prints every aircraft's figures; a wrong name exits 2 with 'did you mean'."""
    out = subprocess.run([sys.executable, "-m", "mission", "aircraft", "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert sorted(data) == sorted(aircraft_names())
    assert data["c172p"]["turn_radius_m"] == pytest.approx(performance("c172p").turn_radius_m, abs=1e-5)
    table = subprocess.run([sys.executable, "-m", "mission", "aircraft"], capture_output=True, text=True, timeout=120,
                           env={**__import__("os").environ, "COLUMNS": "200"})
    assert table.returncode == 0 and all(n in table.stdout for n in aircraft_names())
    bad = subprocess.run([sys.executable, "-m", "mission", "aircraft", "c172"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert "DynamicsInputError: aircraft: expected one of" in bad.stderr and "did you mean 'c172p'" in bad.stderr
