"""The judges of the paper's claims (:mod:`coordinator.results.claims`): pure functions from the
arms a claim needs (:class:`~coordinator.results.summary.ArmFigures`, by role) to (verdict, the
measured figures), and the pieces they share.

Verdicts: *reproduced* (the data support the claim at the stated level), *not
reproduced* (they neither support nor contradict it), *contradicted*
(significant the other way, or a count's 95 % CI wholly outside the claimed
range), *untestable here* (both arms on a floor or ceiling, or too few runs for
any test to reach significance), *untested* (an arm, or the generations the
claim needs, missing). Directional claims are tested one-sided at α = 0.05
(:mod:`coordinator.results.stats`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from coordinator.results import stats
from coordinator.results.numbers import count, metres, pvalue, share
from coordinator.results.summary import SURVIVAL_GENERATION, ArmFigures, RunSummary

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
CONTRADICTED = "contradicted"
UNTESTABLE = "untestable here"
UNTESTED = "untested"

Verdict = tuple[str, str]
Judge = Callable[[dict[str, ArmFigures]], Verdict]


# Pieces the judges share.


def _adequate(runs: Sequence[RunSummary]) -> int:
    return sum(r.adequate for r in runs)


def at_floor(*arms: ArmFigures) -> bool:
    """No run of any of ``arms`` reached adequate and every final best D is below the fit level:
    the algorithm does not learn the task there, so no setting's effect on it can show."""
    return all(not r.adequate and r.best_distance < a.fit_distance for a in arms for r in a.runs)


def combine(verdicts: Sequence[str]) -> str:
    """One verdict of several parts (e.g. one an algorithm): contradicted if any part is, reproduced
    if all are, untestable here if all are, else not reproduced."""
    if CONTRADICTED in verdicts:
        return CONTRADICTED
    for v in (REPRODUCED, UNTESTABLE, UNTESTED):
        if all(x == v for x in verdicts):
            return v
    return NOT_REPRODUCED


def share_at_least(k: int, n: int, level: float) -> str:
    """reproduced if k/n ≥ level; contradicted if the 95 % CI lies wholly below it."""
    if k / n >= level:
        return REPRODUCED
    return CONTRADICTED if stats.proportion_ci(k, n)[1] < level else NOT_REPRODUCED


def _near_share(k: int, n: int, value: float) -> bool:
    lo, hi = stats.proportion_ci(k, n)
    return lo <= value <= hi


def range_verdicts(values_by_label: dict[str, list[float]], low: float, high: float) -> Verdict:
    """A count claimed to lie in low..high per algorithm: reproduced if every median's 95 % CI lies
    wholly inside, contradicted if any lies wholly outside, else not reproduced."""
    inside, outside, parts = [], [], []
    for label, values in values_by_label.items():
        lo, hi = stats.median_ci(values)
        inside.append(low <= lo and hi <= high)
        outside.append(hi < low or lo > high)
        parts.append(f"{label} median {count(float(np.median(values)))} (95 % CI {count(lo)}–{count(hi)})")
    verdict = CONTRADICTED if any(outside) else REPRODUCED if all(inside) else NOT_REPRODUCED
    return verdict, "; ".join(parts)


@dataclass(frozen=True)
class Reading:
    """One measure of "a performs better than b": its one-sided tests (None: untestable here)."""

    better: stats.Test | None  # a better than b
    worse: stats.Test | None  # a worse than b
    text: str


def readings(a: ArmFigures, b: ArmFigures) -> list[Reading]:
    """Performance of a against b: adequate runs (Fisher), final best D and generations to adequate
    (Mann–Whitney U), each one-sided both ways; a measure is untestable if both arms sit on its
    floor or ceiling or no outcome of these run counts could reach significance."""
    ka, na, kb, nb = _adequate(a.runs), len(a.runs), _adequate(b.runs), len(b.runs)
    floor = at_floor(a, b)
    out = []
    can_rise = stats.fisher(na, na, kb, nb, "greater").p < stats.ALPHA
    can_fall = stats.fisher(0, na, kb, nb, "less").p < stats.ALPHA
    out.append(
        Reading(
            stats.fisher(ka, na, kb, nb, "greater") if can_rise and not floor else None,
            stats.fisher(ka, na, kb, nb, "less") if can_fall and not floor else None,
            f"adequate {share(ka, na)} against {share(kb, nb)}",
        )
    )
    mwu_ok = stats.smallest_mwu_p(na, nb, "greater") < stats.ALPHA and not floor
    da, db = [r.best_distance for r in a.runs], [r.best_distance for r in b.runs]
    out.append(
        Reading(
            stats.mann_whitney(da, db, "greater") if mwu_ok else None,
            stats.mann_whitney(da, db, "less") if mwu_ok else None,
            f"final best D median {metres(float(np.median(da)))} against {metres(float(np.median(db)))}",
        )
    )
    ga, gb = [r.generations_to_adequate for r in a.runs], [r.generations_to_adequate for r in b.runs]
    gens_ok = mwu_ok and (ka or kb)
    out.append(
        Reading(
            stats.mann_whitney(ga, gb, "less") if gens_ok else None,
            stats.mann_whitney(ga, gb, "greater") if gens_ok else None,
            f"generations to adequate median {count(stats.quantiles(ga)[1])} against "
            f"{count(stats.quantiles(gb)[1])}",
        )
    )
    return out


def _reading_text(r: Reading, which: str) -> str:
    test = getattr(r, which)
    if test is None:
        return f"{r.text} (untestable here)"
    return f"{r.text}, one-sided p = {pvalue(test.p)}, {test.effect}"


def gain_verdict(a: ArmFigures, b: ArmFigures, worse: bool = False) -> Verdict:
    """ "a performs better (worse: worse) than b": reproduced if a testable measure shows it
    significantly and none significantly the other way; contradicted if one shows the other way;
    untestable here if no measure is testable; else not reproduced."""
    rs = readings(a, b)
    wanted, against = ("worse", "better") if worse else ("better", "worse")
    tests_for = [getattr(r, wanted) for r in rs]
    tests_against = [getattr(r, against) for r in rs]
    text = "; ".join(_reading_text(r, wanted) for r in rs)
    if all(t is None for t in tests_for):
        return UNTESTABLE, text
    if any(t is not None and t.significant() for t in tests_against):
        return CONTRADICTED, text
    if any(t is not None and t.significant() for t in tests_for):
        return REPRODUCED, text
    return NOT_REPRODUCED, text


def no_gain_verdict(a: ArmFigures, b: ArmFigures) -> Verdict:
    """ "a is not significantly better than b": contradicted if a testable measure shows a
    significant gain; untestable here if none is testable; reproduced otherwise."""
    rs = readings(a, b)
    text = "; ".join(_reading_text(r, "better") for r in rs)
    text += (
        f"; trials to adequate (the cost reading) median {count(_median_trials(a))} against "
        f"{count(_median_trials(b))}"
    )
    if all(r.better is None for r in rs):
        return UNTESTABLE, text
    if any(r.better is not None and r.better.significant() for r in rs):
        return CONTRADICTED, text
    return REPRODUCED, text


def _median_d(arm: ArmFigures) -> float:
    return float(np.median([r.best_distance for r in arm.runs]))


def _median_trials(arm: ArmFigures) -> float | None:
    return stats.quantiles([r.trials_to_adequate for r in arm.runs])[1]


def fewer(a: Sequence[float], b: Sequence[float]) -> tuple[str, str]:
    """ "a takes fewer than b" (never = ∞): reproduced if one-sided MWU p < ALPHA, contradicted if the
    other way; untestable here if no run of either got there or too few runs for any p < ALPHA."""
    if not any(map(math.isfinite, (*a, *b))):
        return UNTESTABLE, "no run of either adequate"
    if stats.smallest_mwu_p(len(a), len(b), "less") >= stats.ALPHA:
        return UNTESTABLE, f"{len(a)} and {len(b)} runs: no p below {stats.ALPHA:g} possible"
    test_for, test_against = stats.mann_whitney(a, b, "less"), stats.mann_whitney(a, b, "greater")
    verdict = (
        REPRODUCED
        if test_for.significant()
        else CONTRADICTED
        if test_against.significant()
        else NOT_REPRODUCED
    )
    return verdict, f"one-sided MWU p = {pvalue(test_for.p)}, {test_for.effect}"


def first_fit_generation(run: RunSummary, level: float) -> float:
    """The first generation (0-based) whose best D reached ``level`` m; inf if none did."""
    return next((g for g, d in enumerate(run.generation_best) if d >= level), math.inf)


# The judges, one a claim.


def within_20_generations(arms: dict[str, ArmFigures]) -> Verdict:
    parts, verdicts = [], []
    for label, arm in arms.items():
        if arm.generation_limit < 20:
            return UNTESTED, f"{arm.name} stops at {arm.generation_limit} generations, before 20"
        k = sum(r.generations_to_adequate <= 20 for r in arm.runs)
        verdicts.append(share_at_least(k, len(arm.runs), 0.5))
        parts.append(f"{label} {share(k, len(arm.runs))}")
    return combine(verdicts), "; ".join(parts)


def fewer_generations(arms: dict[str, ArmFigures]) -> Verdict:
    p, m = arms["pitt1"], arms["mich1"]
    gp, gm = [r.generations_to_adequate for r in p.runs], [r.generations_to_adequate for r in m.runs]
    verdict, test = fewer(gp, gm)
    text = f"median Pitt1 {count(stats.quantiles(gp)[1])}, Mich1 {count(stats.quantiles(gm)[1])} generations"
    return verdict, f"{text}; {test} (a = Pitt1)"


def adequate_at_start(arms: dict[str, ArmFigures]) -> Verdict:
    runs = arms["pitt1"].runs
    k = sum(r.generations_to_adequate == 1 for r in runs)  # a count: 1 is adequate at generation 0
    return share_at_least(k, len(runs), 0.25), share(k, len(runs))


def about_share(value: float, counted: Callable[[RunSummary], bool]) -> Judge:
    def judge(arms: dict[str, ArmFigures]) -> Verdict:
        pooled: dict[str, list[RunSummary]] = {}
        for name, arm in arms.items():
            pooled.setdefault("Pitt1" if name.startswith("pitt1") else "Mich1", []).extend(arm.runs)
        near, parts = [], []
        for label, runs in pooled.items():
            k = sum(bool(counted(r)) for r in runs)
            near.append(_near_share(k, len(runs), value))
            parts.append(f"{label} {share(k, len(runs))}")
        return (REPRODUCED if all(near) else CONTRADICTED), "; ".join(parts)

    return judge


def fewer_trials(arms: dict[str, ArmFigures]) -> Verdict:
    p, m = arms["pitt1"], arms["mich1"]
    tp, tm = [r.trials_to_adequate for r in p.runs], [r.trials_to_adequate for r in m.runs]
    verdict, test = fewer(tm, tp)
    text = f"median Mich1 {count(stats.quantiles(tm)[1])}, Pitt1 {count(stats.quantiles(tp)[1])} trials"
    return verdict, f"{text}; {test} (a = Mich1)"


def rule_counts(distinct: str, total: str, low: int, high: int) -> Judge:
    """A judge of a rule count claimed to lie in low..high: distinct rules, the duplicates shown."""

    def judge(arms: dict[str, ArmFigures]) -> Verdict:
        values, dupes = {}, []
        for label, a in arms.items():
            name = "Pitt1" if label == "pitt1" else "Mich1"
            values[name] = [getattr(r, distinct) for r in a.runs]
            extra = np.median([getattr(r, total) - getattr(r, distinct) for r in a.runs])
            dupes.append(f"{name} duplicates median {count(float(extra))}")
        verdict, text = range_verdicts(values, low, high)
        return verdict, f"distinct: {text}; {'; '.join(dupes)}"

    return judge


def closed_in_never_surmounted(arms: dict[str, ArmFigures]) -> Verdict:
    parts, verdicts = [], []
    for label, arm in arms.items():
        replayed = [r.closed_start_adequate for r in arm.runs if r.closed_start_adequate is not None]
        if not replayed:
            return UNTESTED, f"{arm.name}: no run replayed from the closed start"
        k, n = sum(replayed), len(replayed)
        against_paper = stats.fisher(k, n, 0, 20, "greater")
        verdicts.append(
            REPRODUCED if k == 0 else CONTRADICTED if against_paper.significant() else NOT_REPRODUCED
        )
        parts.append(
            f"{'Pitt1' if label == 'pitt1' else 'Mich1'} {k}/{n} adequate from the closed start "
            f"(against the paper's 0/20: one-sided Fisher p = {pvalue(against_paper.p)})"
        )
    return combine(verdicts), "; ".join(parts)


def harder_for_mich1(arms: dict[str, ArmFigures]) -> Verdict:
    verdict, text = gain_verdict(arms["pitt1"], arms["mich1"])
    return verdict, f"a = Pitt1, b = Mich1: {text}"


def plateau_after_44(arms: dict[str, ArmFigures]) -> Verdict:
    arm = arms["mich1"]
    late = [r for r in arm.runs if len(r.generation_best) > 44]
    if not late:
        return UNTESTED, f"{arm.name}: no run got past generation 44"
    at44 = [r.generation_best[44] for r in late]
    last = [r.best_distance for r in late]
    improved = stats.wilcoxon_greater(last, at44)
    level = float(np.median(last))
    text = (
        f"generation best D median {metres(float(np.median(at44)))} at generation 44, {metres(level)} at the "
        f"last ({len(late)} runs); one-sided Wilcoxon p = {pvalue(improved.p)}, {improved.effect}; "
        f"fit level {metres(arm.fit_distance)}"
    )
    if improved.significant():
        return CONTRADICTED, text
    if level < arm.fit_distance:
        return NOT_REPRODUCED, text + ": a plateau below it (a rule set that never learns)"
    return REPRODUCED, text


def pitt1_advantage(arms: dict[str, ArmFigures]) -> Verdict:
    parts, fors, againsts = [], [], []
    for where in ("open", "closed"):
        p, m = arms[f"pitt1-{where}"], arms[f"mich1-{where}"]
        dp, dm = [r.best_distance for r in p.runs], [r.best_distance for r in m.runs]
        t_for, t_against = stats.mann_whitney(dp, dm, "greater"), stats.mann_whitney(dp, dm, "less")
        fors.append(t_for.significant())
        againsts.append(t_against.significant())
        parts.append(
            f"{where}: final best D Pitt1 {metres(_median_d(p))}, Mich1 {metres(_median_d(m))}, "
            f"one-sided MWU p = {pvalue(t_for.p)}, {t_for.effect}"
        )
    verdict = CONTRADICTED if any(againsts) else REPRODUCED if all(fors) else NOT_REPRODUCED
    return verdict, "; ".join(parts)


HIGHLY_FIT = 0.6
"""Figures 4 and 5's "highly fit" read as D ≥ this × the maze's diagonal (8.49 m on the warehouse):
Figure 4's trajectory passes a central doorway into the bottom-right quadrant. The straight run east
from the open start reaches 5.7 m (the closed-in room's west wall), so the adequate D (5.66 m) does not
tell a controller from a rule set that never turns there."""
PAPER_GENERATIONS = {"pitt1": 4, "mich1": 37}
"""Figures 4 and 5: the generations at which the paper shows Pitt1's and Mich1's highly fit rule sets."""


def highly_fit_timing(arms: dict[str, ArmFigures]) -> Verdict:
    verdicts, parts = [], []
    for label, arm in arms.items():
        paper = PAPER_GENERATIONS[label]
        if arm.generation_limit <= paper:
            return UNTESTED, f"{arm.name} stops at {arm.generation_limit} generations"
        level = HIGHLY_FIT * arm.diagonal
        firsts = [first_fit_generation(r, level) for r in arm.runs]
        k = sum(g <= paper for g in firsts)
        verdicts.append(share_at_least(k, len(firsts), 0.5))
        q1, med, q3 = stats.quantiles(firsts)
        parts.append(
            f"{'Pitt1' if label == 'pitt1' else 'Mich1'}: best D ≥ {metres(level)} by generation {paper} in "
            f"{share(k, len(firsts))}; the first such generation median {count(med)} "
            f"(IQR {count(q1)}–{count(q3)})"
        )
    return combine(verdicts), "; ".join(parts)


def generation8_survives(arms: dict[str, ArmFigures]) -> Verdict:
    arm = arms["pitt1"]
    known = [r.survived_at_generation for r in arm.runs if r.survived_at_generation is not None]
    if not known:
        return UNTESTED, f"{arm.name}: no run reached generation {SURVIVAL_GENERATION}"
    k, n = sum(known), len(known)
    return share_at_least(k, n, 0.5), f"generation {SURVIVAL_GENERATION}'s best lasted 200 s in {share(k, n)}"


def smaller_rule_sets(arms: dict[str, ArmFigures]) -> Verdict:
    names = ("rules-50", "rules-25", "rules-10")
    fr = [_adequate(arms[n].runs) / len(arms[n].runs) for n in names]
    ds = [_median_d(arms[n]) for n in names]
    monotone = fr[0] >= fr[1] >= fr[2] and ds[0] >= ds[1] >= ds[2]
    verdict, text = gain_verdict(arms["rules-10"], arms["rules-50"], worse=True)
    steps = "; ".join(
        f"{n.split('-')[1]} rules: adequate {fr[i]:.2f}, final best D {metres(ds[i])}"
        for i, n in enumerate(names)
    )
    if verdict == REPRODUCED and not monotone:
        verdict = NOT_REPRODUCED
    return verdict, f"{steps}; 10 against 50: {text}" + ("" if monotone else "; not monotone")


def knee(arms: dict[str, ArmFigures]) -> Verdict:
    if at_floor(arms["rules-25"], arms["rules-50"], arms["rules-100"]):
        return UNTESTABLE, "no arm learns the task (floor)"
    med = {n: _median_d(a) for n, a in arms.items()}
    g1, g2 = med["rules-50"] - med["rules-25"], med["rules-100"] - med["rules-50"]
    d100 = [r.best_distance for r in arms["rules-100"].runs]
    d50 = [r.best_distance for r in arms["rules-50"].runs]
    gain = stats.mann_whitney(d100, d50, "greater")
    text = (
        f"median final best D gain 25→50 rules {g1:+.2f} m, 50→100 rules {g2:+.2f} m; 100 against 50 "
        f"one-sided MWU p = {pvalue(gain.p)}, {gain.effect}"
    )
    if g1 <= 0:
        return NOT_REPRODUCED, text + " (no gain from 25 to 50 rules: no knee to see)"
    if g2 < g1:
        return REPRODUCED, text
    return (CONTRADICTED if gain.significant() else NOT_REPRODUCED), text


def sporadic_population_10(arms: dict[str, ArmFigures]) -> Verdict:
    runs = arms["population-10"].runs
    k, n = _adequate(runs), len(runs)
    verdict = CONTRADICTED if k == 0 else REPRODUCED if k <= n / 2 else NOT_REPRODUCED
    return verdict, f"adequate {share(k, n)}"


def no_gain(a: str, b: str) -> Judge:
    return lambda arms: no_gain_verdict(arms[a], arms[b])


def more_volatile(arms: dict[str, ArmFigures]) -> Verdict:
    a, b = arms["parents-25"], arms["paper"]
    if at_floor(a, b):
        return UNTESTABLE, "neither arm learns the task (floor): its spread is noise"
    da, db = [r.best_distance for r in a.runs], [r.best_distance for r in b.runs]
    iqr = {k: float(np.subtract(*np.percentile(v, [75, 25]))) for k, v in (("a", da), ("b", db))}
    test = stats.brown_forsythe(da, db)
    wider = iqr["a"] > iqr["b"]
    verdict = (REPRODUCED if wider else CONTRADICTED) if test.significant() else NOT_REPRODUCED
    return verdict, (
        f"IQR of final best D: 25 parents {metres(iqr['a'])}, 50 parents {metres(iqr['b'])}; "
        f"Brown–Forsythe p = {pvalue(test.p)} (two-sided)"
    )


def detrimental(arms: dict[str, ArmFigures]) -> Verdict:
    verdict, text = gain_verdict(arms["rules-100"], arms["paper"], worse=True)
    return verdict, text


def slight_improvement(arms: dict[str, ArmFigures]) -> Verdict:
    a, b = arms["rules-400"], arms["paper"]
    verdict, text = gain_verdict(a, b)
    ma, mb = _median_d(a), _median_d(b)
    text += f"; gain in median final best D {ma - mb:+.2f} m (linear: +{mb:.2f} m)"
    if verdict == REPRODUCED and ma - mb >= mb:
        verdict = NOT_REPRODUCED
        text += ", not less than linear"
    return verdict, text
