"""The planner's words, defined once for every package: the tasks, objectives, solvers, fuzzy methods, planners
and formulations (imports nothing of avops, so dynamics and logs may use it)."""

from __future__ import annotations

from enum import Enum, IntEnum


class Task(IntEnum):
    """The three tasks every target needs, in the order they must happen."""

    CLASSIFY = 0
    ATTACK = 1
    VERIFY = 2

    @property
    def label(self) -> str:
        return self.name.lower()

    def __str__(self) -> str:  # messages name the task ("attack"), not its number; JSON writes `label`
        return self.label

    @classmethod
    def from_label(cls, label: str) -> "Task":
        return cls[label.upper()]


TASK_LABELS = tuple(t.label for t in Task)


class Objective(str, Enum):
    """What the plan optimises (FORMULATION.md "Objectives")."""

    MAKESPAN = "makespan"
    FLIGHT_TIME = "flight-time"
    SURVIVORS = "survivors"


class Solver(str, Enum):
    """MILP solvers reached through CasADi."""

    CBC = "cbc"
    HIGHS = "highs"
    BONMIN = "bonmin"


class FuzzyMethod(str, Enum):
    """How triangular times enter the crisp MILP (FORMULATION.md "Fuzzy times")."""

    EXPECTED = "expected"
    ROBUST = "robust"


class Planner(str, Enum):
    """Who makes the plan: the MILP (proven optimal) or a baseline heuristic (planner.baselines)."""

    MILP = "milp"
    LOCAL_SEARCH = "local-search"
    GREEDY = "greedy"
    AUCTION = "auction"
    GENETIC = "genetic"


class Formulation(str, Enum):
    """The MILP formulations (planner.solve.FORMULATIONS builds each): the paper's, and the route model."""

    PAPER = "paper"
    FAST = "fast"
