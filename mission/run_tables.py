"""avops run's flight-time table, cached on disk by scenario content, options and the dynamics that time it, and its planner settings."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import logging
import os
from pathlib import Path
from typing import Any

import dynamics
from dynamics.flight_time import TABLE_SOURCE
from logs.errors import OutputError
from logs.files import atomic_write
from mission.run_options import RunOptions
from mission.scenario import Scenario, flight_time_table
from planner import Problem, Settings
from planner.errors import TableError

log = logging.getLogger(__name__)


def cache_dir() -> Path:
    """The folder of the cached tables: $XDG_CACHE_HOME/avops/tables (~/.cache without it)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "avops" / "tables"


@functools.cache
def _dynamics_digest() -> str:
    """A digest of the code and aircraft models that time the legs: a cached table is reused only by the
    dynamics that made it (a changed geometry or guidance times legs differently)."""
    root = Path(dynamics.__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in (".py", ".xml", ".json")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def table_cache_path(sc: Scenario, opts: RunOptions, scenario_text: bytes) -> Path:
    """Where `flight_table` caches the scenario's table: keyed by scenario content, options and dynamics."""
    method = opts.method or sc.environment.method.value
    seed = sc.environment.seed if opts.seed is None else opts.seed
    env = sc.environment
    key_src = json.dumps({"scenario": hashlib.sha256(scenario_text).hexdigest(), "method": method, "seed": seed,
                          "env": [env.wind_speed_m_s, env.wind_from_deg, env.turbulence.value], "format": 2,
                          "dynamics": _dynamics_digest()})
    return cache_dir() / (hashlib.sha256(key_src.encode()).hexdigest()[:32] + ".json")


def flight_table(sc: Scenario, opts: RunOptions, scenario_text: bytes, source: str = TABLE_SOURCE) -> Problem:
    """The scenario's flight-time table, cached on disk by scenario content and options; `source` names it in the
    planner's messages."""
    method = opts.method or sc.environment.method.value
    seed = sc.environment.seed if opts.seed is None else opts.seed
    path = table_cache_path(sc, opts, scenario_text)
    if opts.table_cache and path.exists():
        # the cache is ours, not the user's: an entry whose table does not match its digest (`{}`, cut, edited) is
        # rebuilt, never blamed on the scenario (a digest: validating a 30x40 table costs minutes)
        try:
            entry = json.loads(path.read_text())
            text = json.dumps(entry["table"])
            if hashlib.sha256(text.encode()).hexdigest() != entry["table_sha256"]:
                raise ValueError("the table does not match its sha256")
            return Problem.from_table(entry["table"], source)
        except (OSError, ValueError, RecursionError, KeyError, TypeError, TableError) as exc:
            log.warning("%s: damaged table cache entry discarded (%s: %s); timing the table again", path, type(exc).__name__, exc)
    table = dataclasses.replace(flight_time_table(sc, method=method, seed=seed), source=source)
    if opts.table_cache:
        with contextlib.suppress(OSError, OutputError):
            path.parent.mkdir(parents=True, exist_ok=True)
            data = table.to_table()
            text = json.dumps(data)  # a concurrent run never reads half a file (atomic_write)
            atomic_write(path, json.dumps({"table_sha256": hashlib.sha256(text.encode()).hexdigest(), "table": data}))
    return table


def planner_settings(sc: Scenario, opts: RunOptions) -> Settings:
    """Planner settings from the scenario's [planner] section and the command line."""
    p = sc.planner
    kwargs: dict[str, Any] = {"objective": p.objective.value, "solver": opts.solver or p.solver.value,
                              "time_limit_s": p.time_limit_s}
    if p.formulation:
        kwargs["formulation"] = p.formulation
    if p.fuzzy is not None:
        kwargs["fuzzy"] = p.fuzzy.value
    if p.alpha is not None:
        kwargs["alpha"] = p.alpha
    kwargs["planner"] = p.planner.value
    return Settings(**kwargs)
