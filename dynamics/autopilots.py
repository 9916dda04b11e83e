"""Aircraft measured on an autopilot (`avops aircraft --characterise --autopilot`): the entries and their files' section."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from dynamics.aircraft_data import CACHE_FILE_NAME, DATA_PATH, Aircraft, Performance, cache_dir, read_data, write_data
from dynamics.errors import DynamicsInputError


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
    turn-entry lag, the airspeeds flown, the autopilot parameters (name, value) it was measured with, and the
    height-change lag (`LegPerformance.height_change_lag_s`; 0 in an entry written before it was measured)."""

    aircraft: Aircraft
    performance: Performance
    turn_entry_lag_s: float
    airspeeds: tuple[AirspeedPoint, ...]
    params: tuple[tuple[str, float], ...]
    height_change_lag_s: float = 0.0

    def to_json(self) -> dict:
        ac = {k: float(f"{v:.9g}") if isinstance(v, float) else v for k, v in dataclasses.asdict(self.aircraft).items()}
        return {"aircraft": ac, "performance": self.performance.to_json(), "turn_entry_lag_s": round(self.turn_entry_lag_s, 3),
                "airspeeds": [{k: round(v, 4) for k, v in dataclasses.asdict(a).items()} for a in self.airspeeds],
                "params": dict(self.params), "height_change_lag_s": round(self.height_change_lag_s, 3)}

    @classmethod
    def from_json(cls, data: dict) -> AutopilotEntry:
        try:
            return cls(Aircraft(**data["aircraft"]), Performance.from_json(data["performance"]), float(data["turn_entry_lag_s"]),
                       tuple(AirspeedPoint(**a) for a in data["airspeeds"]),
                       tuple((str(k), float(v)) for k, v in data["params"].items()), float(data.get("height_change_lag_s", 0.0)))
        except (KeyError, TypeError) as exc:
            raise DynamicsInputError(f"autopilot aircraft entry: expected aircraft, performance, turn_entry_lag_s, airspeeds "
                                     f"and params, found {sorted(data) if isinstance(data, dict) else data!r} ({exc})") from exc


_AUTOPILOT_MEMO: dict[str, AutopilotEntry] | None = None


def _read_autopilot(path: Path) -> dict[str, AutopilotEntry]:
    try:
        data = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):  # a broken file is reported by read_data when read for figures
        return {}
    section = data.get("autopilot", {}) if isinstance(data, dict) else {}
    return {name: AutopilotEntry.from_json(rec) for name, rec in section.items()}


def autopilot_section(path: Path) -> dict:
    """The "autopilot" section of the data file at `path` in its JSON form ({} if none): what a write keeps."""
    return {name: e.to_json() for name, e in _read_autopilot(path).items()}


def autopilot_entries() -> dict[str, AutopilotEntry]:
    """The autopilot entries: the user cache's, overridden by the committed data's (memoised per process)."""
    global _AUTOPILOT_MEMO
    if _AUTOPILOT_MEMO is None:
        _AUTOPILOT_MEMO = {**_read_autopilot(cache_dir() / CACHE_FILE_NAME), **_read_autopilot(DATA_PATH)}
    return _AUTOPILOT_MEMO


def autopilot_entry(name: str) -> AutopilotEntry | None:
    """The autopilot entry `name`, None for a JSBSim aircraft (or an unknown name)."""
    return autopilot_entries().get(name)


def write_autopilot_entry(entry: AutopilotEntry, path: Path | None = None) -> Path:
    """Merge `entry` into the "autopilot" section of a data file (default: the user cache's, where avops finds it)."""
    global _AUTOPILOT_MEMO
    path = path or cache_dir() / CACHE_FILE_NAME
    section = autopilot_section(path)
    section[entry.aircraft.name] = entry.to_json()
    write_data(path, read_data(path), autopilot=section)
    _AUTOPILOT_MEMO = None  # dynamics.aircraft.performance looks an entry up before its memo of JSBSim figures
    return path


def autopilot_names() -> list[str]:
    """Names of the autopilot-measured entries (committed data and user cache), sorted case-insensitively."""
    return sorted(autopilot_entries(), key=str.lower)
