"""How to plan: planner, objective, solver, formulation, fuzzy method, alpha level, time limit and gap."""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.errors import PlannerError
from planner.vocabulary import FuzzyMethod, Objective, Planner, Solver


class SettingsError(PlannerError):
    """Raised when settings are out of range (bad usage: exit code 2)."""

    exit_code = 2


@dataclass(frozen=True)
class Settings:
    """Planner settings. `alpha` is the possibility level of the robust method (0 widest cut, 1 modal values);
    `time_limit_s` bounds the whole solve in wall seconds (heuristic, model building and every solver call;
    None: no limit); `gap` stops as soon as the proven relative gap (objective - bound) / |objective| is at
    most this (None: prove optimality). `formulation` names an entry of planner.solve.FORMULATIONS. `planner`
    picks who plans; for a baseline, `milp_bound` also runs the MILP (same limits) for its proven bound, so the
    baseline's gap is against the MILP's bound, and `seed` drives its random choices."""

    objective: Objective = Objective.MAKESPAN
    solver: Solver = Solver.CBC
    formulation: str = "fast"
    fuzzy: FuzzyMethod = FuzzyMethod.EXPECTED
    alpha: float = 0.5
    time_limit_s: float | None = None
    gap: float | None = None
    planner: Planner = Planner.MILP
    milp_bound: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        # Accept plain strings for the enum fields (CLI, JSON) and normalise them.
        for name, enum in (("objective", Objective), ("solver", Solver), ("fuzzy", FuzzyMethod),
                           ("planner", Planner)):
            value = getattr(self, name)
            if not isinstance(value, enum):
                try:
                    object.__setattr__(self, name, enum(value))
                except ValueError as exc:
                    choices = ", ".join(e.value for e in enum)
                    raise SettingsError(f"{name}: expected one of {choices}, found {value!r}") from exc
        if not (isinstance(self.alpha, (int, float)) and 0.0 <= self.alpha <= 1.0):
            raise SettingsError(f"alpha: expected a number in [0, 1], found {self.alpha!r}")
        if self.time_limit_s is not None and not (self.time_limit_s > 0 and math.isfinite(self.time_limit_s)):
            raise SettingsError(f"time_limit_s: expected a number of seconds > 0, found {self.time_limit_s!r}")
        if self.gap is not None and not (isinstance(self.gap, (int, float)) and 0.0 <= self.gap < 1.0):
            raise SettingsError(f"gap: expected a relative gap in [0, 1), found {self.gap!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise SettingsError(f"seed: expected an integer >= 0, found {self.seed!r}")
