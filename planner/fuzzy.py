"""Triangular fuzzy times: sums, Yager's expected value (ranking) and alpha cuts (FORMULATION.md "Fuzzy times")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Triangle:
    """A triangular fuzzy time (l, m, u) with l <= m <= u; sums add component-wise, crisp offsets shift it."""

    l: float
    m: float
    u: float

    @classmethod
    def crisp(cls, t: float) -> "Triangle":
        return cls(t, t, t)

    def __add__(self, other: "Triangle | float") -> "Triangle":
        if isinstance(other, Triangle):
            return Triangle(self.l + other.l, self.m + other.m, self.u + other.u)
        return Triangle(self.l + other, self.m + other, self.u + other)

    __radd__ = __add__

    @property
    def expected(self) -> float:
        """Yager's index (l + 2m + u) / 4, the ranking value of the `expected` method."""
        return (self.l + 2.0 * self.m + self.u) / 4.0

    def cut(self, alpha: float) -> tuple[float, float]:
        """The alpha cut [l + alpha (m - l), u - alpha (u - m)]: alpha = 0 is the support, 1 the modal value."""
        return self.l + alpha * (self.m - self.l), self.u - alpha * (self.u - self.m)

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.l, self.m, self.u)


def expected(lmu: np.ndarray) -> np.ndarray:
    """Expected values of triangles stacked on the last axis (…, 3) -> (…)."""
    return (lmu[..., 0] + 2.0 * lmu[..., 1] + lmu[..., 2]) / 4.0


def cut_low(lmu: np.ndarray, alpha: float) -> np.ndarray:
    """Lower alpha-cut ends of triangles stacked on the last axis."""
    return lmu[..., 0] + alpha * (lmu[..., 1] - lmu[..., 0])


def cut_high(lmu: np.ndarray, alpha: float) -> np.ndarray:
    """Upper alpha-cut ends of triangles stacked on the last axis."""
    return lmu[..., 2] - alpha * (lmu[..., 2] - lmu[..., 1])
