"""The aircraft registry: bundled JSBSim models with operating points and JSBSim-characterised performance.

Usage::

    from dynamics.aircraft import get_aircraft, aircraft_names, performance

    aircraft_names()                 # ['aerosonde', 'c172p', 'J3Cub', 't6texan2', 'x8']
    ac = get_aircraft("c172p")       # Aircraft; a wrong name raises DynamicsInputError with the
                                     # registered names and "did you mean ..."
    ac.cruise_alt_m, ac.cruise_tas_m_s, ac.bank_limit_deg, ac.loiter_radius_m, ac.gear_up
    ac.guidance                      # GuidanceSpec for dynamics.guidance.Pilot
    perf = performance("c172p")      # Performance, characterised from JSBSim runs (see below)
    perf.cruise_tas_m_s, perf.turn_radius_m, perf.turn_rate_deg_s, perf.climb_rate_m_s,
    perf.sink_rate_m_s, perf.fuel_flow_kg_s, perf.endurance_s, perf.loiter_period_s

Where performance comes from, in order: the data committed in `dynamics/aircraft_data.json`
(keyed by JSBSim version and aircraft, with a digest of the operating point and guidance spec so
stale figures are never used); then the user cache (`$AVOPS_CACHE_DIR`, else
`$XDG_CACHE_HOME/avops`, else `~/.cache/avops`, file `aircraft_data.json`); else the aircraft is
characterised now (about a second of CPU per aircraft) and the result cached. `characterise()`
always runs JSBSim; `avops aircraft --characterise` rewrites the committed file.

Characterisation (calm air, at the cruise altitude, flown by `dynamics.guidance.Pilot`):
cruise — trimmed at the cruise true airspeed, 60 s hold: mean TAS, throttle and fuel flow;
turn — heading hold with a heading demand that stays 120 deg ahead, so bank sits at the limit:
steady turn rate and radius (TAS / rate); loiter — one captured 360 deg at the loiter radius:
period; climb/descent — 300 m altitude changes at the guidance's demanded rates: the realised
mean vertical speed; max climb — full-energy demand at cruise airspeed (the guidance keeps the
airspeed and climbs with what the throttle gives); turbulence — straight and level at the cruise
TAS command in JSBSim's light and moderate turbulence (three seeds, 120 s each): the mean TAS the
aircraft makes good (a power-limited aircraft falls below its command as the throttle saturates
in downdrafts, one cruising near idle rises above it in updrafts; the flight-time model times legs
with it); the same 300 m climbs and descents in that turbulence (three seeds each): their rates and the mean TAS
meanwhile (at idle or full power the guidance puts height first and the airspeed takes the rest: the model
times a leg's height change with them, `Performance.height_change`).

Autopilot entries (`autopilot_names()`, e.g. `arduplane-sitl`) are measured on a real autopilot by
`avops aircraft --characterise --autopilot ADDR` (mission.characterise) and kept in the data file's
"autopilot" section (and the user cache's): `get_aircraft` and `performance` serve them like the
JSBSim ones, with their turn-entry lag (`autopilot_entry`); they fly in no JSBSim, so
`jsbsim_aircraft` refuses them (exit code 2) for what needs a JSBSim model.
"""

from __future__ import annotations

import dataclasses
import difflib
import logging
import math
import time
from pathlib import Path

from dynamics.aircraft_data import (CACHE_FILE_NAME, DATA_FORMAT, DATA_PATH, Aircraft, HeightChange, Performance, cache_dir,
                                    read_data, write_data)
from dynamics.autopilots import (AirspeedPoint, AutopilotEntry, autopilot_entries, autopilot_entry, autopilot_names,
                                 autopilot_section, write_autopilot_entry)
from dynamics.errors import DynamicsInputError
from dynamics.fdm import JSBSIM_VERSION, Atmosphere, Turbulence
from dynamics.geodesy import direct
from dynamics.guidance import Pilot, Turn

log = logging.getLogger(__name__)

TURBULENCE_SEEDS = (1, 2, 3)  # JSBSim turbulence seeds of the turbulence characterisation

__all__ = [
    "CACHE_FILE_NAME", "DATA_FORMAT", "DATA_PATH", "TURBULENCE_SEEDS", "Aircraft", "AirspeedPoint", "AutopilotEntry",
    "Performance", "aircraft_names", "autopilot_entry", "autopilot_names", "cache_dir", "characterise", "get_aircraft",
    "jsbsim_aircraft", "performance", "registry", "write_autopilot_entry", "write_committed_data",
]


_REGISTRY: dict[str, Aircraft] = {
    a.name: a
    for a in (
        Aircraft(
            name="J3Cub",
            model="J3Cub",
            description="Piper J-3 Cub: slow high-wing trainer, 65 kt cruise",
            cruise_alt_m=1000.0,
            cruise_tas_m_s=36.0,
            bank_limit_deg=30.0,
            loiter_radius_m=400.0,
            climb_rate_m_s=1.5,
            sink_rate_m_s=2.0,
            min_tas_m_s=25.0,
            max_tas_m_s=45.0,
        ),
        Aircraft(
            name="c172p",
            model="c172p",
            description="Cessna 172P: four-seat single, 100 kt cruise",
            cruise_alt_m=1000.0,
            cruise_tas_m_s=51.4,
            bank_limit_deg=30.0,
            loiter_radius_m=700.0,
            climb_rate_m_s=3.0,
            sink_rate_m_s=3.0,
            min_tas_m_s=33.0,
            max_tas_m_s=65.0,
        ),
        Aircraft(
            name="t6texan2",
            model="t6texan2",
            description="Beechcraft T-6 Texan II: turboprop trainer, 175 kt cruise, gear up",
            cruise_alt_m=1000.0,
            cruise_tas_m_s=90.0,
            bank_limit_deg=40.0,
            loiter_radius_m=1400.0,
            climb_rate_m_s=6.0,
            sink_rate_m_s=6.0,
            gear_up=True,
            min_tas_m_s=60.0,
            max_tas_m_s=140.0,
        ),
        # avops' own models (dynamics/models/, sources cited in each file and in the README).
        Aircraft(
            name="aerosonde",
            model="aerosonde",
            description="Aerosonde UAV: 11 kg, 2.9 m span, electric (Beard & McLain), 25 m/s cruise",
            cruise_alt_m=1000.0,
            cruise_tas_m_s=25.0,
            bank_limit_deg=40.0,
            loiter_radius_m=160.0,
            climb_rate_m_s=2.5,
            sink_rate_m_s=2.5,
            min_tas_m_s=20.0,
            max_tas_m_s=32.0,
        ),
        Aircraft(
            name="x8",
            model="x8",
            description="Skywalker X8: 3.4 kg, 2.1 m span electric flying wing (Gryte et al. 2018), 18 m/s cruise",
            cruise_alt_m=1000.0,
            cruise_tas_m_s=18.0,
            bank_limit_deg=35.0,
            loiter_radius_m=120.0,
            climb_rate_m_s=2.0,
            sink_rate_m_s=1.5,
            min_tas_m_s=14.0,
            max_tas_m_s=25.0,
        ),
    )
}


def aircraft_names() -> list[str]:
    """Names of the registered JSBSim aircraft, sorted case-insensitively (`autopilot_names` has the others)."""
    return sorted(_REGISTRY, key=str.lower)


def registry() -> dict[str, Aircraft]:
    """A copy of the registry, name -> Aircraft."""
    return dict(_REGISTRY)


def get_aircraft(name: str) -> Aircraft:
    """The registered aircraft `name`; DynamicsInputError lists the registered names and suggests."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        pass
    entry = autopilot_entries().get(name) if isinstance(name, str) else None
    if entry is not None:
        return entry.aircraft
    # the list names the JSBSim aircraft (`avops aircraft` lists the autopilot entries too); suggestions come from both
    names = aircraft_names()
    lower = {n.lower(): n for n in names + autopilot_names()}
    close = difflib.get_close_matches(str(name).lower(), list(lower), n=2, cutoff=0.4)
    hint = f"; did you mean {' or '.join(repr(lower[c]) for c in close)}?" if close else ""
    raise DynamicsInputError(f"aircraft: expected one of {', '.join(names)}, found {name!r}{hint}")


def jsbsim_aircraft(name: str) -> Aircraft:
    """The registered aircraft `name` when JSBSim flies it; DynamicsInputError (exit code 2) for an autopilot entry,
    which has no JSBSim model (`--method simulate`, `avops vehicle`, characterisation in JSBSim need one)."""
    ac = get_aircraft(name)
    if ac.source != "JSBSim":
        raise DynamicsInputError(
            f"aircraft {ac.name}: measured on {ac.source}, not a JSBSim aircraft: it has flight times (avops times "
            f"--method model) but nothing to simulate; fly it on its autopilot, or pick one of {', '.join(aircraft_names())}")
    return ac


# -- characterisation --------------------------------------------------------------------------------


def characterise(name: str) -> Performance:
    """Fly aircraft `name` in JSBSim (calm air) and measure its Performance; see the module docstring."""
    ac = jsbsim_aircraft(name)
    t_wall = time.perf_counter()
    alt = ac.cruise_alt_m

    # Cruise: 20 s to settle, 60 s averaged.
    fdm = ac.start_fdm(heading_deg=0.0)
    pilot = Pilot(fdm, ac.guidance)
    throttle_trim = fdm.throttle_norm
    fuel0 = fdm.fuel_kg
    pilot.step(20.0)
    tas_sum = thr_sum = flow_sum = 0.0
    n = 0
    for _ in range(60):
        pilot.step(1.0)
        tas_sum += fdm.tas_m_s
        thr_sum += fdm.throttle_norm
        flow_sum += fdm.fuel_flow_kg_s
        n += 1
    cruise_tas = tas_sum / n
    cruise_thr = thr_sum / n
    flow = flow_sum / n

    # Level turn at the bank limit: keep the heading demand 120 deg ahead of the nose.
    def chase(degrees_ahead: float) -> None:
        pilot.fly_heading(math.degrees(fdm.heading_rad) + degrees_ahead, alt_m=alt, airspeed_m_s=ac.cruise_tas_m_s)

    for _ in range(10):  # 20 s to roll in and settle
        chase(120.0)
        pilot.step(2.0)
    psi0 = fdm.heading_rad
    t0 = fdm.time_s
    turned = 0.0
    prev = psi0
    for _ in range(30):
        chase(120.0)
        pilot.step(1.0)
        now = fdm.heading_rad
        turned += math.remainder(now - prev, 2.0 * math.pi)
        prev = now
    rate_rad_s = abs(turned) / (fdm.time_s - t0)
    turn_radius = fdm.tas_m_s / rate_rad_s

    # Loiter: capture, then one full circle.
    fdm = ac.start_fdm(heading_deg=0.0)
    pilot = Pilot(fdm, ac.guidance)

    center = direct(fdm.position, 90.0, ac.loiter_radius_m)
    pilot.loiter(center, ac.loiter_radius_m, Turn.RIGHT)
    pilot.step_until(lambda s: s.loiter_captured, 600.0)
    pilot.run_until_loiter_angle(90.0, 600.0)  # settle on the circle first
    t_start = pilot.status().event_time_s
    s = pilot.run_until_loiter_angle(450.0, 900.0)
    loiter_period = s.event_time_s - t_start

    # Climb and descent: 300 m each way at the cruise command, rate and mean TAS between 20% and 80% of the change;
    # in turbulence (after 20 s to settle) the means of the three seeds'.
    def height_change(delta_m: float, level: Turbulence = Turbulence.NONE, seed: int = 0) -> tuple[float, float]:
        fdm_v = ac.start_fdm(heading_deg=0.0)
        p = Pilot(fdm_v, ac.guidance)
        if level is not Turbulence.NONE:
            fdm_v.set_atmosphere(Atmosphere(0.0, 0.0, level, seed))
            p.step(20.0)
        start_m = fdm_v.alt_m
        p.hold(alt_m=start_m + delta_m, airspeed_m_s=ac.cruise_tas_m_s)
        a0 = start_m + 0.2 * delta_m
        a1 = start_m + 0.8 * delta_m
        up = delta_m > 0
        s0 = p.step_until(lambda st: (st.alt_m >= a0) if up else (st.alt_m <= a0), 900.0)
        tas = []
        s1 = p.step_until(lambda st: tas.append(fdm_v.tas_m_s) or ((st.alt_m >= a1) if up else (st.alt_m <= a1)), 900.0)
        return abs(s1.alt_m - s0.alt_m) / (s1.time_s - s0.time_s), sum(tas) / len(tas)

    def height_changes(level: Turbulence) -> HeightChange:
        flights = [(height_change(300.0, level, seed), height_change(-300.0, level, seed))
                   for seed in (TURBULENCE_SEEDS if level is not Turbulence.NONE else (0,))]
        def mean(k: int, i: int) -> float:
            return sum(f[k][i] for f in flights) / len(flights)
        return HeightChange(mean(0, 0), mean(1, 0), mean(0, 1), mean(1, 1))

    calm_change = height_changes(Turbulence.NONE)
    climb, sink = calm_change.climb_rate_m_s, calm_change.sink_rate_m_s

    # Max climb at cruise airspeed: demand far more than the aircraft can give; the envelope's floor at
    # the cruise airspeed keeps the full-power climb from trading airspeed for height.
    fdm_m = ac.start_fdm(heading_deg=0.0)
    p = Pilot(fdm_m, dataclasses.replace(ac.guidance, climb_rate_m_s=50.0, min_airspeed_m_s=ac.cruise_tas_m_s))
    p.hold(alt_m=alt + 3000.0)
    s0 = p.step(30.0)
    s1 = p.step(30.0)
    max_climb = (s1.alt_m - s0.alt_m) / (s1.time_s - s0.time_s)

    # Turbulence: straight and level at the cruise command, after 20 s to settle; three seeds of 120 s.
    def turbulent_tas(level: Turbulence) -> float:
        total = 0.0
        n = 0
        for seed in TURBULENCE_SEEDS:
            fdm_t = ac.start_fdm(heading_deg=0.0)
            fdm_t.set_atmosphere(Atmosphere(0.0, 0.0, level, seed))
            p = Pilot(fdm_t, ac.guidance)
            p.step(20.0)
            for _ in range(120):
                p.step(1.0)
                total += fdm_t.tas_m_s
                n += 1
        return total / n

    light = turbulent_tas(Turbulence.LIGHT)
    moderate = turbulent_tas(Turbulence.MODERATE)
    light_change = height_changes(Turbulence.LIGHT)
    moderate_change = height_changes(Turbulence.MODERATE)

    wall = time.perf_counter() - t_wall
    log.info("characterised %s in %.2f s", name, wall)
    return Performance(
        aircraft=ac.name,
        jsbsim_version=JSBSIM_VERSION,
        digest=ac.digest(),
        cruise_alt_m=alt,
        cruise_tas_m_s=cruise_tas,
        cruise_throttle_norm=cruise_thr if math.isfinite(cruise_thr) else throttle_trim,
        turn_radius_m=turn_radius,
        turn_rate_deg_s=math.degrees(rate_rad_s),
        bank_limit_deg=ac.bank_limit_deg,
        loiter_radius_m=ac.loiter_radius_m,
        loiter_period_s=loiter_period,
        climb_rate_m_s=climb,
        sink_rate_m_s=sink,
        max_climb_rate_m_s=max(max_climb, climb),
        fuel_flow_kg_s=flow,
        fuel_kg=fuel0,
        endurance_s=fuel0 / flow if flow > 0.0 else 0.0,
        light_turbulence_tas_m_s=light,
        moderate_turbulence_tas_m_s=moderate,
        climb_tas_m_s=calm_change.climb_tas_m_s,
        sink_tas_m_s=calm_change.sink_tas_m_s,
        light_turbulence_climb_rate_m_s=light_change.climb_rate_m_s,
        light_turbulence_sink_rate_m_s=light_change.sink_rate_m_s,
        light_turbulence_climb_tas_m_s=light_change.climb_tas_m_s,
        light_turbulence_sink_tas_m_s=light_change.sink_tas_m_s,
        moderate_turbulence_climb_rate_m_s=moderate_change.climb_rate_m_s,
        moderate_turbulence_sink_rate_m_s=moderate_change.sink_rate_m_s,
        moderate_turbulence_climb_tas_m_s=moderate_change.climb_tas_m_s,
        moderate_turbulence_sink_tas_m_s=moderate_change.sink_tas_m_s,
        characterisation_wall_s=wall,
    )


# -- data file and cache -----------------------------------------------------------------------------


def _lookup(path: Path, ac: Aircraft) -> Performance | None:
    rec = read_data(path).get(JSBSIM_VERSION, {}).get(ac.name)
    if rec is None:
        return None
    perf = Performance.from_json(rec)
    if perf.digest != ac.digest():
        log.info("%s: stale performance for %s (operating point changed)", path, ac.name)
        return None
    return perf


_MEMO: dict[str, Performance] = {}


def performance(name: str) -> Performance:
    """The characterised Performance of aircraft `name` for this JSBSim version: committed data,
    else the user cache, else characterised now and cached on disk."""
    ac = get_aircraft(name)
    entry = autopilot_entry(ac.name)
    if entry is not None:  # first: an entry written in this process (write_autopilot_entry) outranks the memo
        return entry.performance
    memo = _MEMO.get(ac.name)
    if memo is not None:
        return memo
    perf = _lookup(DATA_PATH, ac)
    if perf is None:
        cache = cache_dir() / CACHE_FILE_NAME
        perf = _lookup(cache, ac)
        if perf is None:
            log.warning("no performance data for %s on JSBSim %s: characterising (cached in %s)", ac.name, JSBSIM_VERSION, cache)
            perf = characterise(ac.name)
            data = read_data(cache)
            data.setdefault(JSBSIM_VERSION, {})[ac.name] = perf.to_json()
            try:
                write_data(cache, data, autopilot_section(cache))
            except OSError as exc:  # a read-only home still gets its figures, only not cached
                log.warning("could not cache performance of %s in %s: %s", ac.name, cache, exc)
    _MEMO[ac.name] = perf
    return perf


def write_committed_data(performances: list[Performance], path: Path = DATA_PATH) -> Path:
    """Merge `performances` into the committed data file (what `avops aircraft --characterise` does)."""
    data = read_data(path)
    for perf in performances:
        data.setdefault(perf.jsbsim_version, {})[perf.aircraft] = perf.to_json()
        _MEMO.pop(perf.aircraft, None)
    write_data(path, data, autopilot_section(path))
    return path
