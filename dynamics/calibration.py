"""A leg's performance: the registry's figures and the turn-entry lag fitted to JSBSim flights (and its cache file).

The lag is the one figure the model takes from flights of its own legs (`characterise_turn_entry`), so the
performance a table is timed with is built here, above the model (`dynamics.legs`) and the flights
(`dynamics.simulation`) it is fitted with; `write_calibration` refits it and drops the performance cached on it.
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
from dataclasses import replace
from pathlib import Path
from typing import Sequence

from dynamics import aircraft as registry
from dynamics.errors import DynamicsInputError
from dynamics.fdm import JSBSIM_VERSION, Turbulence
from dynamics.geodesy import GeoPoint, direct
from dynamics.legs import Leg, model_leg_time
from dynamics.simulation import simulate_leg_time
from dynamics.task_geometry import LegPerformance, Task

log = logging.getLogger(__name__)

#: Committed calibration data of this module (keyed by JSBSim version, then aircraft).
CALIBRATION_PATH = Path(__file__).with_name("flight_time_data.json")
CALIBRATION_FORMAT = 1
_CALIBRATION_FILE_NAME = "flight_time_data.json"
_LAG_MEMO: dict[str, float] = {}
_PERF_CACHE: dict[tuple[str, str], LegPerformance] = {}


def leg_performance(aircraft: str, turbulence: str = "none") -> LegPerformance:
    """The leg performance of a registered aircraft in `turbulence` (none, light, moderate): its characterised
    Performance (dynamics.aircraft) with the mean airspeed it makes good at the cruise command there, level and in
    its height changes, and their rates there, and its turn-entry lag (this module's calibration data); cached per
    process."""
    key = (aircraft, turbulence)
    perf = _PERF_CACHE.get(key)
    if perf is None:
        calm = _PERF_CACHE.get((aircraft, "none"))
        if calm is None:
            calm = _PERF_CACHE[(aircraft, "none")] = replace(registry_performance(aircraft), turn_entry_lag_s=turn_entry_lag_s(aircraft))
        if turbulence == "none":
            return calm
        figures = registry.performance(aircraft)
        change = figures.height_change(turbulence)
        # The guidance's altitude reference moves at the calm rates, and the aircraft follows it: a turbulent height
        # change measured faster (a J3Cub's 1.80 m/s climb in moderate turbulence against 1.50 calm, between 20 and 80 %
        # of 300 m) is one catching up with it after a gust, not a rate to plan with; a slower one is (an X8 sinks at
        # 1.34 m/s there against 1.50).
        perf = _PERF_CACHE[key] = replace(
            calm, airspeed_ratio=figures.turbulence_tas_m_s(turbulence) / calm.tas_m_s,
            climb_rate_m_s=min(calm.climb_rate_m_s, change.climb_rate_m_s),
            sink_rate_m_s=min(calm.sink_rate_m_s, change.sink_rate_m_s), climb_airspeed_ratio=change.climb_tas_m_s / calm.tas_m_s,
            sink_airspeed_ratio=change.sink_tas_m_s / calm.tas_m_s).at_airspeed(calm.tas_m_s)
    return perf


def registry_performance(name: str) -> LegPerformance:
    """LegPerformance from the registry alone (no turn-entry lag; an autopilot entry's height-change lag)."""
    ac = registry.get_aircraft(name)
    perf = registry.performance(name)
    change = perf.height_change("none")
    return LegPerformance(
        aircraft=ac.name,
        tas_m_s=perf.cruise_tas_m_s,
        turn_rate_deg_s=perf.turn_rate_deg_s,
        turn_entry_lag_s=0.0,
        climb_rate_m_s=perf.climb_rate_m_s,
        sink_rate_m_s=perf.sink_rate_m_s,
        loiter_radius_m=ac.loiter_radius_m,
        height_change_lag_s=entry.height_change_lag_s if (entry := registry.autopilot_entry(name)) is not None else 0.0,
        climb_airspeed_ratio=change.climb_tas_m_s / perf.cruise_tas_m_s,
        sink_airspeed_ratio=change.sink_tas_m_s / perf.cruise_tas_m_s,
    )


def calibration_legs(aircraft: str, count: int, seed: int, *, wind_max_m_s: float = 10.0) -> list[Leg]:
    """`count` seeded random level legs (2-5 km, any headings, wind 0..wind_max_m_s) for `aircraft`."""
    ac = registry.get_aircraft(aircraft)
    rng = random.Random(f"{aircraft}:{seed}")
    legs = []
    for _ in range(count):
        start = GeoPoint(47.0 + rng.uniform(-0.05, 0.05), 8.0 + rng.uniform(-0.05, 0.05), 600.0 + rng.uniform(0.0, 400.0))
        target = direct(start, rng.uniform(0.0, 360.0), rng.uniform(2000.0, 5000.0))
        legs.append(
            Leg(ac.name, start, rng.uniform(0.0, 360.0), target.with_alt(start.alt_m), Task.CLASSIFY, False,
                rng.uniform(0.0, wind_max_m_s), rng.uniform(0.0, 360.0), "none", rng.randrange(2**31))
        )
    return legs


def characterise_turn_entry(aircraft: str, legs: int = 16, seed: int = 0) -> float:
    """Fly `legs` calibration legs in JSBSim and fit the turn-entry lag (s) that makes the model's
    times best match (least squares on relative error, lag searched on a 0.02 s grid in [0, 4])."""
    base = registry_performance(aircraft)
    sample = calibration_legs(base.aircraft, legs, seed)
    flown = [simulate_leg_time(leg, base).time_s for leg in sample]
    best = (math.inf, 0.0)
    for k in range(201):
        perf = replace(base, turn_entry_lag_s=0.02 * k)
        err = sum(((model_leg_time(leg, perf).time_s - t) / t) ** 2 for leg, t in zip(sample, flown))
        best = min(best, (err, round(0.02 * k, 2)))
    log.info("%s: turn-entry lag %.2f s (rms relative error %.3f%%)", aircraft, best[1], 100 * math.sqrt(best[0] / legs))
    return best[1]


def _calibration_key(aircraft: str) -> tuple[str, str]:
    ac = registry.get_aircraft(aircraft)
    return JSBSIM_VERSION, f"{ac.name}:{ac.digest()}"


def _read_calibration(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except json.JSONDecodeError as exc:
        raise DynamicsInputError(f"{path}: expected flight-time calibration JSON, found invalid JSON ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != CALIBRATION_FORMAT:
        raise DynamicsInputError(f"{path}: expected {{'format': {CALIBRATION_FORMAT}, 'turn_entry_lag_s': {{...}}}}")
    return data.get("turn_entry_lag_s", {})


def _write_calibration(path: Path, table: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": CALIBRATION_FORMAT,
        # the file's own words, as committed: dynamics.flight_time re-exports the function
        "about": "Turn-entry lag of each aircraft's guidance, fitted by dynamics.flight_time.characterise_turn_entry "
        "to JSBSim flights; keyed by JSBSim version then 'aircraft:digest'. Regenerate: "
        "avops times --calibrate",
        "turn_entry_lag_s": table,
    }
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def turn_entry_lag_s(aircraft: str) -> float:
    """The turn-entry lag of `aircraft`: committed data, else the user cache, else fitted now and cached."""
    memo = _LAG_MEMO.get(aircraft)
    if memo is not None:
        return memo
    entry = registry.autopilot_entry(aircraft)
    if entry is not None:  # measured on its autopilot with its other figures: nothing to fit in JSBSim
        return entry.turn_entry_lag_s
    version, key = _calibration_key(aircraft)
    lag = _read_calibration(CALIBRATION_PATH).get(version, {}).get(key)
    if lag is None:
        cache = registry.cache_dir() / _CALIBRATION_FILE_NAME
        table = _read_calibration(cache)
        lag = table.get(version, {}).get(key)
        if lag is None:
            log.warning("no turn-entry calibration for %s on JSBSim %s: fitting it (cached in %s)", aircraft, version, cache)
            lag = characterise_turn_entry(aircraft)
            table.setdefault(version, {})[key] = lag
            _write_calibration(cache, table)
    _LAG_MEMO[aircraft] = float(lag)
    return float(lag)


def write_calibration(aircraft: Sequence[str], path: Path = CALIBRATION_PATH) -> dict[str, float]:
    """Fit the turn-entry lag of each aircraft and merge it into the committed data file."""
    table = _read_calibration(path)
    out = {}
    for name in aircraft:
        version, key = _calibration_key(name)
        out[name] = table.setdefault(version, {})[key] = characterise_turn_entry(name)
        _LAG_MEMO.pop(name, None)
        for level in Turbulence:
            _PERF_CACHE.pop((name, level.value), None)
    _write_calibration(path, table)
    return out
