"""Size limits of avops inputs (targets, vehicles, samples, timed legs, MCAP record bytes), raised with the AVOPS_LIMITS environment variable.

One form everywhere: AVOPS_LIMITS=targets=100,vehicles=80 (any subset of the names below). An environment
variable reaches every command and the processes they start (batch runs, LocalCluster workers). It lives in
logs/ because logs is the lowest package both mission/ and logs/ may import.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

from logs.errors import LimitError

ENV = "AVOPS_LIMITS"


@dataclass(frozen=True)
class Limits:
    """The limits in force; the defaults admit a 40-target x 40-vehicle scenario."""

    targets: int = 40  # per scenario, table, grid cell
    vehicles: int = 40
    samples: int = 1000  # wind/turbulence draws per table entry
    legs: int = 5_000_000  # flights a flight-time table keeps in memory (estimated up front), about 0.6 kB each: < 4 GB
    mcap_record_mib: int = 64  # one MCAP record (a chunk uncompressed); avops writes 1 MiB chunks

    @property
    def mcap_record_bytes(self) -> int:
        """mcap_record_mib in bytes."""
        return self.mcap_record_mib * 1024 * 1024


def current() -> Limits:
    """The limits: the defaults with AVOPS_LIMITS applied (LimitError, exit 2, when it is malformed)."""
    text = os.environ.get(ENV, "").strip()
    if not text:
        return Limits()
    names = [f.name for f in dataclasses.fields(Limits)]
    changes: dict[str, int] = {}
    for item in text.split(","):
        key, sep, value = (part.strip() for part in item.partition("="))
        if not sep or key not in names:
            raise LimitError(f"{ENV}: expected NAME=N pairs separated by commas with NAME one of {', '.join(names)}, found {item.strip()!r}")
        if not value.isdigit() or int(value) < 1 or len(value) > 18:
            raise LimitError(f"{ENV}: {key}: expected an integer >= 1, found {value!r}")
        changes[key] = int(value)
    return dataclasses.replace(Limits(), **changes)


def check(name: str, found: int, where: str) -> None:
    """LimitError (exit 2) naming `where`, the limit and how to raise it when `found` exceeds limit `name`."""
    limit = getattr(current(), name)
    if found > limit:
        raise LimitError(f"{where}: {found:,} {name} exceed the limit of {limit:,} ({ENV}={name}={found} raises it)")
