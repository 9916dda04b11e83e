"""Triangular fuzzy times (l, m, u) from a leg's nominal and sampled flight times: a Student-t prediction interval."""

from __future__ import annotations

import functools
import math
import statistics
from typing import Sequence

from dynamics.errors import DynamicsInputError

#: Two-sided coverage of the fitted prediction interval for one arrival heading.
PREDICTION_COVERAGE = 0.99


@functools.lru_cache(maxsize=256)
def student_t_quantile(p: float, dof: int) -> float:
    """The p-quantile (0.5 < p < 1) of Student's t with `dof` degrees of freedom (Simpson-integrated
    density, bisection; about 1e-6 absolute)."""
    if not (0.5 < p < 1.0) or dof < 1:
        raise DynamicsInputError(f"student_t_quantile: expected 0.5 < p < 1 and dof >= 1, found p={p!r}, dof={dof!r}")
    c = math.exp(math.lgamma((dof + 1) / 2.0) - math.lgamma(dof / 2.0)) / math.sqrt(dof * math.pi)

    def pdf(x: float) -> float:
        return c * (1.0 + x * x / dof) ** (-(dof + 1) / 2.0)

    def cdf(t: float) -> float:
        n = 4000  # even
        h = t / n
        acc = pdf(0.0) + pdf(t) + sum((4.0 if k % 2 else 2.0) * pdf(k * h) for k in range(1, n))
        return 0.5 + acc * h / 3.0

    lo, hi = 0.0, 1.0
    while cdf(hi) < p:
        lo, hi = hi, 2.0 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if cdf(mid) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-7:
            break
    return 0.5 * (lo + hi)


def triangle(
    nominal_s: Sequence[float], samples: Sequence[Sequence[tuple[float, int]]], margin: float
) -> tuple[float, float, float]:
    """(l, m, u) from per-heading nominal times and per-heading sampled (time_s, mode) pairs.

    m: median over headings of the nominal (forecast-wind) times. The samples of one heading fall
    into modes (1: the direct path suffices, 2: it came back by a teardrop for the height), which
    are fitted apart: a normal prediction interval (coverage PREDICTION_COVERAGE) around each mode's
    mean, with the relative spread pooled over every mode of every heading of the entry (Student t
    on the pooled degrees of freedom). l, u: the extremes over headings and modes, widened by the
    relative `margin`; l >= 0 and l <= m <= u always.
    """
    if not nominal_s or len(nominal_s) != len(samples):
        raise DynamicsInputError("triangle: expected one nominal time and one sample list per heading")
    m = statistics.median(nominal_s)
    groups: list[list[float]] = []
    for xs in samples:
        modes: dict[int, list[float]] = {}
        for t, mode in xs:
            modes.setdefault(mode, []).append(t)
        groups.extend(modes.values())
    dof = sum(len(g) - 1 for g in groups)
    ss = sum(sum((x / statistics.fmean(g) - 1.0) ** 2 for x in g) for g in groups if len(g) > 1)
    rel_sd = math.sqrt(ss / dof) if dof > 0 else 0.0
    k = student_t_quantile(0.5 + PREDICTION_COVERAGE / 2.0, dof) if dof > 0 else 0.0
    lows = list(nominal_s)
    highs = list(nominal_s)
    for g in groups:
        mu = statistics.fmean(g)
        half = k * math.sqrt(1.0 + 1.0 / len(g)) * rel_sd * mu
        lows.append(min(min(g), mu - half))
        highs.append(max(max(g), mu + half))
    low = max(0.0, min(lows) * (1.0 - margin))
    high = max(highs) * (1.0 + margin)
    return min(low, m), m, max(high, m)
