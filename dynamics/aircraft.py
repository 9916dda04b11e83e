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
with it).

Autopilot entries (`autopilot_names()`, e.g. `arduplane-sitl`) are measured on a real autopilot by
`avops aircraft --characterise --autopilot ADDR` (mission.characterise) and kept in the data file's
"autopilot" section (and the user cache's): `get_aircraft` and `performance` serve them like the
JSBSim ones, with their turn-entry lag (`autopilot_entry`); they fly in no JSBSim, so
`jsbsim_aircraft` refuses them (exit code 2) for what needs a JSBSim model.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import logging
import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from dynamics.errors import DynamicsInputError
from dynamics.fdm import JSBSIM_VERSION, Atmosphere, Fdm, Turbulence
from dynamics.geodesy import GeoPoint, direct
from dynamics.guidance import LAWS_VERSION as GUIDANCE_LAWS_VERSION
from dynamics.guidance import GuidanceSpec, Pilot, Turn

log = logging.getLogger(__name__)

DATA_PATH = Path(__file__).with_name("aircraft_data.json")
DATA_FORMAT = 2  # 2: the mean airspeed made good in turbulence
CACHE_FILE_NAME = "aircraft_data.json"

# Where characterisation flies: mid-latitudes, sea-level ground; altitude is the aircraft's cruise.
_CHARACTERISATION_LAT_DEG = 47.0
TURBULENCE_SEEDS = (1, 2, 3)  # JSBSim turbulence seeds of the turbulence characterisation
_CHARACTERISATION_LON_DEG = 8.0


@dataclass(frozen=True)
class Aircraft:
    """A registered aircraft: the JSBSim model, its operating point and the guidance that flies it.

    cruise_alt_m (MSL) and cruise_tas_m_s (true airspeed) are where it is trimmed and characterised;
    bank_limit_deg bounds every turn; loiter_radius_m is its standard loiter (wide enough to be
    held in 10 m/s of wind within the bank limit); gear_up: retract the gear before trimming;
    min_tas_m_s / max_tas_m_s: the true-airspeed envelope the guidance accepts (about 1.3-1.45x the
    clean stall, and below what full power reaches level). JSBSim trims these aircraft at their
    cruise airspeed from near sea level to about 2000 m (J3Cub), 2600 m (c172p), 3000 m+ (t6texan2),
    4000 m+ (aerosonde, x8: electric, no fuel). For the small UAVs, whose models give no stall, the
    envelope keeps the elevator within its range and the alpha of the linear aerodynamics (about 10 deg).
    """

    name: str
    model: str
    description: str
    cruise_alt_m: float
    cruise_tas_m_s: float
    bank_limit_deg: float
    loiter_radius_m: float
    climb_rate_m_s: float
    sink_rate_m_s: float
    gear_up: bool = False
    min_tas_m_s: float = 0.0
    max_tas_m_s: float = math.inf
    source: str = "JSBSim"  # what flies it: "JSBSim", or the autopilot an entry was measured on

    @property
    def guidance(self) -> GuidanceSpec:
        """The GuidanceSpec of this aircraft (bank limit, climb/sink rates, airspeed envelope, default gains)."""
        return GuidanceSpec(
            bank_limit_deg=self.bank_limit_deg,
            climb_rate_m_s=self.climb_rate_m_s,
            sink_rate_m_s=self.sink_rate_m_s,
            min_airspeed_m_s=self.min_tas_m_s,
            max_airspeed_m_s=self.max_tas_m_s,
        )

    def digest(self) -> str:
        """A short digest of what the characterisation depends on: the operating point, the guidance
        spec (the airspeed envelope is left out: characterisation flies inside it) and the version of
        the guidance's laws."""
        envelope = {"min_tas_m_s", "max_tas_m_s", "min_airspeed_m_s", "max_airspeed_m_s"}
        own = {k: v for k, v in dataclasses.asdict(self).items() if k not in envelope | {"source"}}
        spec = {k: v for k, v in dataclasses.asdict(self.guidance).items() if k not in envelope}
        blob = json.dumps([own, spec, GUIDANCE_LAWS_VERSION], sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def start_fdm(self, position: GeoPoint | None = None, heading_deg: float = 0.0, dt_s: float | None = None) -> Fdm:
        """A new Fdm of this aircraft trimmed at `position` (default: the characterisation point at
        cruise altitude), `heading_deg`, cruise TAS, gear as the operating point says."""
        fdm = Fdm(self.model) if dt_s is None else Fdm(self.model, dt_s=dt_s)
        pos = position or GeoPoint(_CHARACTERISATION_LAT_DEG, _CHARACTERISATION_LON_DEG, self.cruise_alt_m)
        fdm.start_trimmed(pos, heading_deg, self.cruise_tas_m_s, gear_up=self.gear_up)
        return fdm


@dataclass(frozen=True)
class Performance:
    """Performance of an aircraft at its operating point, characterised from JSBSim runs (calm air).

    cruise_tas_m_s: mean true airspeed held at cruise power; cruise_throttle_norm: that power;
    turn_radius_m / turn_rate_deg_s: steady level turn at the bank limit and cruise TAS;
    loiter_period_s: one 360 deg loiter at the loiter radius; climb_rate_m_s / sink_rate_m_s:
    realised vertical speeds of the guidance's altitude changes; max_climb_rate_m_s: at full
    energy demand and cruise airspeed; fuel_flow_kg_s at cruise, fuel_kg on board (full tanks),
    endurance_s = fuel_kg / fuel_flow_kg_s (0 if the model has no fuel flow);
    light_turbulence_tas_m_s / moderate_turbulence_tas_m_s: the mean TAS made good at the cruise
    command in that turbulence; characterisation_wall_s: how long the characterisation took.
    """

    aircraft: str
    jsbsim_version: str
    digest: str
    cruise_alt_m: float
    cruise_tas_m_s: float
    cruise_throttle_norm: float
    turn_radius_m: float
    turn_rate_deg_s: float
    bank_limit_deg: float
    loiter_radius_m: float
    loiter_period_s: float
    climb_rate_m_s: float
    sink_rate_m_s: float
    max_climb_rate_m_s: float
    fuel_flow_kg_s: float
    fuel_kg: float
    endurance_s: float
    light_turbulence_tas_m_s: float
    moderate_turbulence_tas_m_s: float
    characterisation_wall_s: float

    def turbulence_tas_m_s(self, turbulence: Turbulence | str) -> float:
        """The mean TAS made good at the cruise command in `turbulence` (the cruise TAS in calm air)."""
        level = Turbulence.parse(turbulence)
        if level is Turbulence.LIGHT:
            return self.light_turbulence_tas_m_s
        if level is Turbulence.MODERATE:
            return self.moderate_turbulence_tas_m_s
        return self.cruise_tas_m_s

    def to_json(self) -> dict:
        """A JSON-ready dict (floats to 9 significant digits: stable diffs, far below the measurement's noise)."""
        out = {}
        for k, v in dataclasses.asdict(self).items():
            out[k] = float(f"{v:.9g}") if isinstance(v, float) else v
        return out

    @classmethod
    def from_json(cls, data: dict) -> Performance:
        """Build from `to_json` output; DynamicsInputError names a missing field."""
        names = [f.name for f in dataclasses.fields(cls)]
        missing = [n for n in names if n not in data]
        if missing:
            raise DynamicsInputError(f"aircraft performance data: missing fields {missing}")
        return cls(**{n: data[n] for n in names})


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


def autopilot_names() -> list[str]:
    """Names of the autopilot-measured entries (committed data and user cache), sorted case-insensitively."""
    return sorted(_autopilot_entries(), key=str.lower)


def registry() -> dict[str, Aircraft]:
    """A copy of the registry, name -> Aircraft."""
    return dict(_REGISTRY)


def get_aircraft(name: str) -> Aircraft:
    """The registered aircraft `name`; DynamicsInputError lists the registered names and suggests."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        pass
    entry = _autopilot_entries().get(name) if isinstance(name, str) else None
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


@dataclass(frozen=True)
class AirspeedPoint:
    """One commanded airspeed of an autopilot characterisation: what it flew level (calm air) and turned at."""

    command_m_s: float
    tas_m_s: float
    turn_rate_deg_s: float
    turn_radius_m: float
    turn_entry_lag_s: float


@dataclass(frozen=True)
class AutopilotEntry:
    """A registry entry measured on an autopilot: the Aircraft and Performance the flight-time model reads, the
    turn-entry lag, the airspeeds flown, and the autopilot parameters (name, value) it was measured with."""

    aircraft: Aircraft
    performance: Performance
    turn_entry_lag_s: float
    airspeeds: tuple[AirspeedPoint, ...]
    params: tuple[tuple[str, float], ...]

    def to_json(self) -> dict:
        ac = {k: float(f"{v:.9g}") if isinstance(v, float) else v for k, v in dataclasses.asdict(self.aircraft).items()}
        return {"aircraft": ac, "performance": self.performance.to_json(), "turn_entry_lag_s": round(self.turn_entry_lag_s, 3),
                "airspeeds": [{k: round(v, 4) for k, v in dataclasses.asdict(a).items()} for a in self.airspeeds],
                "params": dict(self.params)}

    @classmethod
    def from_json(cls, data: dict) -> AutopilotEntry:
        try:
            return cls(Aircraft(**data["aircraft"]), Performance.from_json(data["performance"]), float(data["turn_entry_lag_s"]),
                       tuple(AirspeedPoint(**a) for a in data["airspeeds"]),
                       tuple((str(k), float(v)) for k, v in data["params"].items()))
        except (KeyError, TypeError) as exc:
            raise DynamicsInputError(f"autopilot aircraft entry: expected aircraft, performance, turn_entry_lag_s, airspeeds "
                                     f"and params, found {sorted(data) if isinstance(data, dict) else data!r} ({exc})") from exc


_AUTOPILOT_MEMO: dict[str, AutopilotEntry] | None = None


def _read_autopilot(path: Path) -> dict[str, AutopilotEntry]:
    try:
        data = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):  # a broken file is reported by _read_data when read for figures
        return {}
    section = data.get("autopilot", {}) if isinstance(data, dict) else {}
    return {name: AutopilotEntry.from_json(rec) for name, rec in section.items()}


def _autopilot_entries() -> dict[str, AutopilotEntry]:
    """The autopilot entries: the user cache's, overridden by the committed data's (memoised per process)."""
    global _AUTOPILOT_MEMO
    if _AUTOPILOT_MEMO is None:
        _AUTOPILOT_MEMO = {**_read_autopilot(cache_dir() / CACHE_FILE_NAME), **_read_autopilot(DATA_PATH)}
    return _AUTOPILOT_MEMO


def autopilot_entry(name: str) -> AutopilotEntry | None:
    """The autopilot entry `name`, None for a JSBSim aircraft (or an unknown name)."""
    return _autopilot_entries().get(name)


def write_autopilot_entry(entry: AutopilotEntry, path: Path | None = None) -> Path:
    """Merge `entry` into the "autopilot" section of a data file (default: the user cache's, where avops finds it)."""
    global _AUTOPILOT_MEMO
    path = path or cache_dir() / CACHE_FILE_NAME
    section = {name: e.to_json() for name, e in _read_autopilot(path).items()}
    section[entry.aircraft.name] = entry.to_json()
    _write_data(path, _read_data(path), autopilot=section)
    _AUTOPILOT_MEMO = None
    _MEMO.pop(entry.aircraft.name, None)
    return path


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

    # Climb and descent: 300 m each way, rate measured between 20% and 80% of the change.
    def vertical_rate(delta_m: float) -> float:
        fdm_v = ac.start_fdm(heading_deg=0.0)
        p = Pilot(fdm_v, ac.guidance)
        p.hold(alt_m=alt + delta_m)
        a0 = alt + 0.2 * delta_m
        a1 = alt + 0.8 * delta_m
        up = delta_m > 0
        s0 = p.step_until(lambda st: (st.alt_m >= a0) if up else (st.alt_m <= a0), 900.0)
        s1 = p.step_until(lambda st: (st.alt_m >= a1) if up else (st.alt_m <= a1), 900.0)
        return abs(s1.alt_m - s0.alt_m) / (s1.time_s - s0.time_s)

    climb = vertical_rate(300.0)
    sink = vertical_rate(-300.0)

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
        characterisation_wall_s=wall,
    )


# -- data file and cache -----------------------------------------------------------------------------


def cache_dir() -> Path:
    """The user cache directory of avops ($AVOPS_CACHE_DIR, $XDG_CACHE_HOME/avops or ~/.cache/avops)."""
    env = os.environ.get("AVOPS_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "avops"


def _read_data(path: Path) -> dict:
    """The {version: {aircraft: record}} map in a data file, {} if the file is absent."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return {}
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DynamicsInputError(f"{path}: expected aircraft performance JSON, found invalid JSON ({exc})") from exc
    if isinstance(data, dict) and isinstance(data.get("format"), int) and data["format"] < DATA_FORMAT:
        log.info("%s: performance data of format %s, older than %s: characterised again", path, data["format"], DATA_FORMAT)
        return {}
    if not isinstance(data, dict) or data.get("format") != DATA_FORMAT or not isinstance(data.get("performance"), dict):
        raise DynamicsInputError(f"{path}: expected {{'format': {DATA_FORMAT}, 'performance': {{...}}}}")
    return data["performance"]


def _write_data(path: Path, performance_map: dict, autopilot: dict | None = None) -> None:
    """Write the map atomically (temp file + rename), keys sorted for stable diffs; the file's autopilot entries are
    kept unless `autopilot` replaces them."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if autopilot is None:
        autopilot = {name: e.to_json() for name, e in _read_autopilot(path).items()}
    payload = {
        "format": DATA_FORMAT,
        "about": "Aircraft performance characterised from JSBSim runs by dynamics.aircraft.characterise; "
        "keyed by JSBSim version then aircraft. Regenerate: avops aircraft --characterise",
        "performance": performance_map,
    }
    if autopilot:
        payload["autopilot"] = autopilot
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(payload, fh, indent=2, sort_keys=True)
        fh.write("\n")
    os.replace(tmp, path)


def _lookup(path: Path, ac: Aircraft) -> Performance | None:
    rec = _read_data(path).get(JSBSIM_VERSION, {}).get(ac.name)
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
    memo = _MEMO.get(ac.name)
    if memo is not None:
        return memo
    entry = autopilot_entry(ac.name)
    if entry is not None:
        return entry.performance
    perf = _lookup(DATA_PATH, ac)
    if perf is None:
        cache = cache_dir() / CACHE_FILE_NAME
        perf = _lookup(cache, ac)
        if perf is None:
            log.warning("no performance data for %s on JSBSim %s: characterising (cached in %s)", ac.name, JSBSIM_VERSION, cache)
            perf = characterise(ac.name)
            data = _read_data(cache)
            data.setdefault(JSBSIM_VERSION, {})[ac.name] = perf.to_json()
            try:
                _write_data(cache, data)
            except OSError as exc:  # a read-only home still gets its figures, only not cached
                log.warning("could not cache performance of %s in %s: %s", ac.name, cache, exc)
    _MEMO[ac.name] = perf
    return perf


def write_committed_data(performances: list[Performance], path: Path = DATA_PATH) -> Path:
    """Merge `performances` into the committed data file (what `avops aircraft --characterise` does)."""
    data = _read_data(path)
    for perf in performances:
        data.setdefault(perf.jsbsim_version, {})[perf.aircraft] = perf.to_json()
        _MEMO.pop(perf.aircraft, None)
    _write_data(path, data)
    return path
