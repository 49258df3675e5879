"""The one number format of report.md and the claims: counts, metres, p-values, shares."""

from __future__ import annotations

from coordinator.results.stats import proportion_ci


def count(x: float | None) -> str:
    """A count or a quantile of counts (generations, trials, rules): at most 2 decimals, no trailing
    zeros; None (never, for more than that share of runs) is "never"."""
    if x is None:
        return "never"
    return f"{x:.2f}".rstrip("0").rstrip(".")


def metres(x: float | None) -> str:
    """A distance in m, 2 decimals."""
    return "—" if x is None else f"{x:.2f} m"


def pvalue(p: float | None) -> str:
    """p to 2 significant figures (scientific below 0.001)."""
    if p is None:
        return "—"
    return f"{p:.2g}" if p >= 0.001 else f"{p:.1e}"


def share(k: int, n: int) -> str:
    """k/n with its Clopper–Pearson 95 % CI."""
    ci = proportion_ci(k, n)
    return f"{k}/{n}" if ci is None else f"{k}/{n} (95 % CI {ci[0]:.2f}–{ci[1]:.2f})"


def spread(median: float | None, iqr, unit=count) -> str:
    """A median with its interquartile range, every number in ``unit``'s format."""
    if iqr is None or iqr == [None, None]:
        return unit(median)
    bare = (lambda x: unit(x).removesuffix(" m")) if unit is metres else unit
    return f"{bare(median)} ({bare(iqr[0])}–{bare(iqr[1])})"
