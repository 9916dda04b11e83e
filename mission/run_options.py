"""The choices of one `avops run` (RunOptions), what it leaves (RunResult), and the scenario with the run's overrides."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dynamics.fdm import Turbulence
from mission.scenario import Scenario


@dataclass(frozen=True)
class RunOptions:
    """Choices of one run; None means the scenario's value (then avops's default)."""

    out_path: str | os.PathLike[str] | None = None
    speedup: float | None = None
    seed: int | None = None
    solver: str | None = None
    method: str | None = None
    mavlink_out: str | None = None
    live: bool = False
    live_port: int = 8765
    on_abort: str = "loiter"
    command_line: str = ""
    progress: bool = True
    timeout_s: float | None = None  # wall-clock cap of the flight phase (None: from the plan)
    table_cache: bool = True
    wind_speed_m_s: float | None = None  # overrides of the scenario's environment (batch variations)
    wind_from_deg: float | None = None
    turbulence: str | None = None
    loss: float = 0.0
    fail_vehicle_at_s: tuple[str, float] | None = None  # planted fault: kill this vehicle at this mission time
    sitl_dir: str | os.PathLike[str] | None = None  # --sitl-dir: the ArduPlane SITL folder (None: sitl_dir()'s)
    pace: bool = True  # False: no pacing and no holds (the missions flown as built: model against flight)


@dataclass
class RunResult:
    """What a run leaves: the MCAP path, the report (the `avops logs report --json` form), timings and the exit code."""

    out_path: Path
    report: dict[str, Any]
    exit_code: int
    timings_s: dict[str, float] = field(default_factory=dict)
    replans: int = 0
    plan_status: str = ""
    notes: list[str] = field(default_factory=list)
    mission_s: float = 0.0  # mission time when the flight phase ended


def with_overrides(sc: Scenario, opts: RunOptions) -> Scenario:
    """The scenario with the run's environment overrides (batch variations) applied."""
    changes: dict[str, Any] = {k: v for k, v in (("wind_speed_m_s", opts.wind_speed_m_s), ("wind_from_deg", opts.wind_from_deg))
                               if v is not None}
    if opts.turbulence is not None:
        changes["turbulence"] = Turbulence.parse(opts.turbulence)
    if not changes:
        return sc
    env = sc.environment.model_copy(update=changes)
    return sc.model_copy(update={"environment": env})
