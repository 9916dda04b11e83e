"""The registry's data: Aircraft (operating point, guidance), Performance (characterised figures) and their files."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from dynamics.errors import DynamicsInputError
from dynamics.fdm import Fdm, Turbulence
from dynamics.geodesy import GeoPoint
from dynamics.guidance import LAWS_VERSION as GUIDANCE_LAWS_VERSION
from dynamics.guidance import GuidanceSpec

log = logging.getLogger(__name__)

DATA_PATH = Path(__file__).with_name("aircraft_data.json")
DATA_FORMAT = 3  # 2: the mean airspeed made good in turbulence; 3: height changes in turbulence, and their airspeed
CACHE_FILE_NAME = "aircraft_data.json"

# Where characterisation flies: mid-latitudes, sea-level ground; altitude is the aircraft's cruise.
_CHARACTERISATION_LAT_DEG = 47.0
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
class HeightChange:
    """How an aircraft changes height in one air (calm, light or moderate turbulence), at the cruise command: the
    realised climb and sink rates and the mean true airspeed meanwhile. At idle or full power the guidance puts
    height first, so the airspeed takes what the throttle cannot: in light turbulence an X8 descends at 1.10 times its
    command (it cruises at 1.04 there), a J3Cub climbs at 0.90 (it cruises at 0.97)."""

    climb_rate_m_s: float
    sink_rate_m_s: float
    climb_tas_m_s: float
    sink_tas_m_s: float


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
    command in that turbulence; climb_tas_m_s / sink_tas_m_s: the mean TAS in the climb and descent;
    light_turbulence_* / moderate_turbulence_* climb and sink rates and TAS: the same height changes in that
    turbulence (`height_change`); characterisation_wall_s: how long the characterisation took.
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
    # the height changes' airspeeds and turbulence (None: measured in calm air alone, an autopilot entry's: as in calm air)
    climb_tas_m_s: float | None = None
    sink_tas_m_s: float | None = None
    light_turbulence_climb_rate_m_s: float | None = None
    light_turbulence_sink_rate_m_s: float | None = None
    light_turbulence_climb_tas_m_s: float | None = None
    light_turbulence_sink_tas_m_s: float | None = None
    moderate_turbulence_climb_rate_m_s: float | None = None
    moderate_turbulence_sink_rate_m_s: float | None = None
    moderate_turbulence_climb_tas_m_s: float | None = None
    moderate_turbulence_sink_tas_m_s: float | None = None

    def turbulence_tas_m_s(self, turbulence: Turbulence | str) -> float:
        """The mean TAS made good at the cruise command in `turbulence` (the cruise TAS in calm air)."""
        level = Turbulence.parse(turbulence)
        if level is Turbulence.LIGHT:
            return self.light_turbulence_tas_m_s
        if level is Turbulence.MODERATE:
            return self.moderate_turbulence_tas_m_s
        return self.cruise_tas_m_s

    def height_change(self, turbulence: Turbulence | str) -> HeightChange:
        """The climb and descent in `turbulence` (none: calm air; what was not measured, as in calm air)."""
        level = Turbulence.parse(turbulence)
        calm = HeightChange(self.climb_rate_m_s, self.sink_rate_m_s, _or(self.climb_tas_m_s, self.cruise_tas_m_s),
                            _or(self.sink_tas_m_s, self.cruise_tas_m_s))
        if level is Turbulence.NONE:
            return calm
        figures = [getattr(self, f"{level.value}_turbulence_{k}") for k in ("climb_rate_m_s", "sink_rate_m_s", "climb_tas_m_s",
                                                                            "sink_tas_m_s")]
        return HeightChange(*(_or(x, c) for x, c in zip(figures, dataclasses.astuple(calm))))

    def to_json(self) -> dict:
        """A JSON-ready dict (floats to 9 significant digits: stable diffs, far below the measurement's noise)."""
        out = {}
        for k, v in dataclasses.asdict(self).items():
            if v is not None:
                out[k] = float(f"{v:.9g}") if isinstance(v, float) else v
        return out

    @classmethod
    def from_json(cls, data: dict) -> Performance:
        """Build from `to_json` output; DynamicsInputError names a missing field."""
        fields = dataclasses.fields(cls)
        missing = [f.name for f in fields if f.name not in data and f.default is dataclasses.MISSING]
        if missing:
            raise DynamicsInputError(f"aircraft performance data: missing fields {missing}")
        return cls(**{f.name: data[f.name] for f in fields if f.name in data})


def _or(value: float | None, otherwise: float) -> float:
    return otherwise if value is None else value


def cache_dir() -> Path:
    """The user cache directory of avops ($AVOPS_CACHE_DIR, $XDG_CACHE_HOME/avops or ~/.cache/avops)."""
    env = os.environ.get("AVOPS_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "avops"


def read_data(path: Path) -> dict:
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


def write_data(path: Path, performance_map: dict, autopilot: dict) -> None:
    """Write the map and the "autopilot" section (`dynamics.autopilots.autopilot_section(path)` keeps the file's)
    atomically (temp file + rename), keys sorted for stable diffs."""
    path.parent.mkdir(parents=True, exist_ok=True)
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
