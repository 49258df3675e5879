"""The statistics of an experiment's report and its claims, all through scipy.stats.

Values that may be +inf (a run that never reached adequate) rank last and make
a median or quartile ``None`` once more than that share of runs never got there.
Tests are one-sided where a claim states a direction (``alternative="greater"``:
a tends higher than b) and two-sided in the report's comparisons table.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

ALPHA = 0.05
"""Significance level of every test in the report (no correction for the number of tests)."""


def finite(x: float | None) -> float | None:
    """``x``, or None where it is missing or infinite (JSON has no infinity)."""
    return None if x is None or not math.isfinite(x) else x


def quantiles(values: Sequence[float], qs: Sequence[float] = (0.25, 0.5, 0.75)) -> list[float | None]:
    """Quantiles (linear interpolation) of values that may hold +inf (never); None where inf."""
    if not len(values):
        return [None for _ in qs]
    v = np.sort(np.asarray(values, dtype=float))
    out = []
    for q in qs:
        pos = q * (len(v) - 1)
        lo, hi = v[math.floor(pos)], v[math.ceil(pos)]
        x = lo if lo == hi else lo + (hi - lo) * (pos - math.floor(pos))
        out.append(finite(float(x)))
    return out


def proportion_ci(k: int, n: int) -> tuple[float, float] | None:
    """Clopper–Pearson (exact) 95 % interval of k successes in n."""
    if n == 0:
        return None
    ci = stats.binomtest(k, n).proportion_ci(0.95, method="exact")
    return float(ci.low), float(ci.high)


def median_ci(values: Sequence[float]) -> tuple[float, float] | None:
    """Distribution-free 95 % interval of the median: the order statistics the binomial(n, 1/2) puts
    at least 95 % between (the widest, min–max, for n < 6, where no pair reaches 95 %)."""
    v = np.sort(np.asarray(values, dtype=float))
    n = len(v)
    if n == 0:
        return None
    lo = int(stats.binom.ppf(0.025, n, 0.5))  # order statistic lo (1-based) .. n + 1 - lo
    if lo < 1 or stats.binom.cdf(n - lo, n, 0.5) - stats.binom.cdf(lo - 1, n, 0.5) < 0.95:
        lo = max(lo - 1, 1)
    return float(v[lo - 1]), float(v[n - lo])


@dataclass(frozen=True)
class Test:
    """A test's outcome: p, and the effect it measured (``effect`` in words)."""

    p: float
    effect: str

    def significant(self) -> bool:
        return self.p < ALPHA


def mann_whitney(a: Sequence[float], b: Sequence[float], alternative: str = "two-sided") -> Test | None:
    """Mann–Whitney U; effect: P(a > b) + ½ P(a = b), the common-language effect size."""
    if not len(a) or not len(b):
        return None
    ranked_a, ranked_b = _ranked(a, b)
    u = float(stats.mannwhitneyu(ranked_a, ranked_b, alternative="two-sided").statistic)
    superiority = u / (len(a) * len(b))
    if len(set(ranked_a) | set(ranked_b)) == 1:  # all tied: no evidence either way
        p = 1.0
    else:
        p = float(stats.mannwhitneyu(ranked_a, ranked_b, alternative=alternative).pvalue)
    return Test(p, f"P(a > b) = {superiority:.2f}")


def _ranked(a: Sequence[float], b: Sequence[float]) -> tuple[list[float], list[float]]:
    """a and b with +inf (never) replaced by one value above every finite one (ranked last, tied)."""
    finite_values = [x for x in (*a, *b) if math.isfinite(x)]
    top = (max(finite_values) if finite_values else 0.0) + 1.0
    return [x if math.isfinite(x) else top for x in a], [x if math.isfinite(x) else top for x in b]


def fisher(ka: int, na: int, kb: int, nb: int, alternative: str = "two-sided") -> Test | None:
    """Fisher's exact test on successes ka of na against kb of nb; effect: the difference of shares."""
    if not na or not nb:
        return None
    p = float(stats.fisher_exact([[ka, na - ka], [kb, nb - kb]], alternative=alternative).pvalue)
    return Test(p, f"shares {ka / na:.2f} − {kb / nb:.2f} = {ka / na - kb / nb:+.2f}")


def wilcoxon_greater(after: Sequence[float], before: Sequence[float]) -> Test:
    """Wilcoxon signed-rank test that ``after`` is higher than ``before`` (paired)."""
    diff = np.subtract(after, before)
    p = 1.0 if not np.any(diff) else float(stats.wilcoxon(after, before, alternative="greater").pvalue)
    return Test(p, f"median change {float(np.median(diff)):+.2f}")


def brown_forsythe(a: Sequence[float], b: Sequence[float]) -> Test:
    """Brown–Forsythe test (Levene's about the median) of equal spread, two-sided."""
    if len(set(a) | set(b)) == 1:
        return Test(1.0, "no spread")
    return Test(float(stats.levene(a, b, center="median").pvalue), "spread")


def smallest_mwu_p(na: int, nb: int, alternative: str = "two-sided") -> float:
    """The smallest p a Mann–Whitney U test of na against nb runs can give (complete separation)."""
    if not na or not nb:
        return 1.0
    p = 1.0 / math.comb(na + nb, na)
    return p if alternative != "two-sided" else min(1.0, 2 * p)
