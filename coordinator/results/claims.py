"""The paper's claims (Pipe & Carse, abstract, §5 and §6) as data, each with a judge.

A :class:`Claim` is its section, the paper's exact words, what is measured, the
rule that decides the verdict, the arms it needs (:class:`Role`: an algorithm on
a maze from a start, with the engine settings the claim varies; unnamed ones at
Tables 2 and 3's values) and its judge: a pure function from those arms'
:class:`~coordinator.results.summary.ArmFigures` to (verdict, measured figures).

:func:`judge_all` picks the claims by the arms an experiment has (:func:`chosen`):
a claim one of whose arms the experiment holds (for a claim that varies a
setting, one of those varied) is judged; one it holds only some of is
*untested*, naming the arms missing. A claim with Mich1 arms is judged once for
each Mich1 credit the experiment ran.

Verdicts: *reproduced* (the data support the claim at the stated level), *not
reproduced* (they neither support nor contradict it), *contradicted*
(significant the other way, or a count's 95 % CI wholly outside the claimed
range), *untestable here* (both arms on a floor or ceiling, or too few runs for
any test to reach significance), *untested* (an arm, or the generations the
claim needs, missing). Directional claims are tested one-sided at α = 0.05.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from coordinator.results import stats
from coordinator.results.numbers import count, metres, pvalue, share
from coordinator.results.summary import SURVIVAL_GENERATION, ArmFigures, RunSummary

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
CONTRADICTED = "contradicted"
UNTESTABLE = "untestable here"
UNTESTED = "untested"

PAPER_SETTINGS = {"pitt1": {"population": 40, "rules": 50}, "mich1": {"rules": 200, "parents": 50}}
"""Tables 2 and 3: the settings of an arm a claim needs, unless the claim varies them."""

Verdict = tuple[str, str]
Judge = Callable[[dict[str, ArmFigures]], Verdict]


@dataclass(frozen=True)
class Role:
    """An arm a claim needs: ``algorithm`` on ``maze`` from ``start``, with ``settings`` (engine
    parameters; the others of PAPER_SETTINGS at the paper's values). Any Mich1 credit matches."""

    algorithm: str
    maze: str
    start: str
    settings: tuple[tuple[str, int], ...] = ()

    def wanted(self) -> dict:
        return {**PAPER_SETTINGS[self.algorithm], **dict(self.settings)}

    def matches(self, arm: ArmFigures) -> bool:
        return (arm.algorithm, arm.maze, arm.start) == (self.algorithm, self.maze, self.start) and all(
            arm.settings.get(k) == v for k, v in self.wanted().items()
        )

    def describe(self) -> str:
        settings = ", ".join(f"{k} {v}" for k, v in self.wanted().items())
        return f"{self.algorithm} on {self.maze}/{self.start} ({settings})"


def role(algorithm: str, where: str, **settings: int) -> Role:
    """A Role from "maze/start"."""
    maze, start = where.split("/")
    return Role(algorithm, maze, start, tuple(sorted(settings.items())))


@dataclass(frozen=True)
class Claim:
    """One claim: where it is, the paper's words, what is measured, the rule, its arms and judge."""

    key: str
    section: str
    quote: str
    measures: str
    rule: str
    roles: dict[str, Role]
    judge: Judge = field(repr=False)


# ---------------------------------------------------------------------------------------------
# Pieces the judges share (pure functions of run summaries).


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
    """One measure of "a performs better than b": its one-sided test (None: untestable here)."""

    name: str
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
            "adequate runs",
            stats.fisher(ka, na, kb, nb, "greater") if can_rise and not floor else None,
            stats.fisher(ka, na, kb, nb, "less") if can_fall and not floor else None,
            f"adequate {share(ka, na)} against {share(kb, nb)}",
        )
    )
    mwu_ok = stats.smallest_mwu_p(na, nb, "greater") < stats.ALPHA and not floor
    da, db = [r.best_distance for r in a.runs], [r.best_distance for r in b.runs]
    out.append(
        Reading(
            "final best D",
            stats.mann_whitney(da, db, "greater") if mwu_ok else None,
            stats.mann_whitney(da, db, "less") if mwu_ok else None,
            f"final best D median {metres(float(np.median(da)))} against {metres(float(np.median(db)))}",
        )
    )
    ga, gb = [r.generations_to_adequate for r in a.runs], [r.generations_to_adequate for r in b.runs]
    gens_ok = mwu_ok and (ka or kb)
    out.append(
        Reading(
            "generations to adequate",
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


# ---------------------------------------------------------------------------------------------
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
    k = sum(r.generations_to_adequate == 1 for r in runs)
    return share_at_least(k, len(runs), 0.25), share(k, len(runs))


def _about_share(value: float, counted: Callable[[RunSummary], bool]) -> Judge:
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


def _rule_counts(distinct: str, total: str, low: int, high: int) -> Judge:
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


def _no_gain(a: str, b: str) -> Judge:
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


# ---------------------------------------------------------------------------------------------
# The claims.

CORRIDOR = "corridor/left"
OPEN = "warehouse/open"
CLOSED_IN = "warehouse/closed"
BOTH_CORRIDOR = {"pitt1": role("pitt1", CORRIDOR), "mich1": role("mich1", CORRIDOR)}
ALL_MAZES = {
    f"{alg}-{where.split('/')[-1]}": role(alg, where)
    for alg in ("pitt1", "mich1")
    for where in (CORRIDOR, OPEN, CLOSED_IN)
}
FIT = "D ≥ 0.4 × the maze's diagonal (the D of an adequate trial)"

CLAIMS: tuple[Claim, ...] = (
    Claim(
        "C1a", "§5",
        "Either of the two architectures were able to form good obstacle avoiding trajectories through "
        "this environment within 20 generations.",
        "corridor: runs adequate within 20 generations, per algorithm",
        "reproduced if at least half of each algorithm's runs are; contradicted if either's 95 % CI lies "
        "wholly below one half",
        BOTH_CORRIDOR, within_20_generations,
    ),
    Claim(
        "C1b", "§5",
        "Even here though, the superior global search of Pitt1 found adequate solutions in fewer generations",
        "corridor: generations to the first adequate trial (never = ∞)",
        "reproduced if Pitt1's are fewer (one-sided MWU p < 0.05); contradicted if Mich1's are",
        BOTH_CORRIDOR, fewer_generations,
    ),
    Claim(
        "C1c", "§5",
        "there was an adequate solution in the initial randomly selected population for this run, and this "
        "was not untypical for this architecture and this maze",
        "corridor: Pitt1 runs adequate at generation 0",
        "reproduced if at least a quarter are; contradicted if the 95 % CI lies wholly below a quarter",
        {"pitt1": role("pitt1", CORRIDOR)}, adequate_at_start,
    ),
    Claim(
        "C1d", "§5",
        "in approximately 80% of the experiments conducted to date on both architectures the population "
        "would converge on a good solution",
        "runs adequate in some generation over the three mazes, per algorithm",
        "reproduced if 0.8 lies in both algorithms' 95 % CIs; contradicted if outside either",
        ALL_MAZES, _about_share(0.8, lambda r: r.adequate),
    ),
    Claim(
        "C1e", "§5",
        "In the other 20% of cases the population converged on a good solution, and then diverged again",
        "runs adequate in some generation and not in the last, over the three mazes, per algorithm",
        "reproduced if 0.2 lies in both algorithms' 95 % CIs; contradicted if outside either",
        ALL_MAZES, _about_share(0.2, lambda r: r.lost_adequate),
    ),
    Claim(
        "C2", "abstract, §6",
        "In simpler environments Mich1 was typically able to find adequate solutions with significantly "
        "fewer fitness evaluations.",
        "corridor: trials to the first adequate trial (never = ∞)",
        "reproduced if Mich1's are fewer (one-sided MWU p < 0.05); contradicted if Pitt1's are",
        BOTH_CORRIDOR, fewer_trials,
    ),
    Claim(
        "C6a", "§5",
        "For both architectures, although there were normally less than 5 rules with large turning angles "
        "as output in the best individual",
        "corridor, best-ever rule set: distinct active rules with |θ| ≥ π/2 (duplicates shown)",
        "reproduced if each algorithm's median's 95 % CI lies below 5; contradicted if either lies wholly "
        "at 5 or more",
        BOTH_CORRIDOR, _rule_counts("distinct_large_turn_rules", "large_turn_rules", 0, 4),
    ),
    Claim(
        "C6b", "§5",
        "typically 20 to 50 rules became active at some point in a trial",
        "corridor, best-ever rule set: distinct rules that fired above the cut-off (duplicates shown)",
        "reproduced if each algorithm's median's 95 % CI lies in 20..50; contradicted if either lies wholly "
        "outside",
        BOTH_CORRIDOR, _rule_counts("distinct_active_rules", "active_rules", 20, 50),
    ),
    Claim(
        "C3", "§5",
        "Figure 4 also shows a trajectory generated by the best rule set at generation 4 of Pitt1. [...] "
        "Figure 5 shows an example trajectory generated by Mich1 at generation 37 [...] both of the "
        "controllers illustrated in figures 4 and 5 were highly fit individuals.",
        "warehouse/open: the first generation whose best rule set is highly fit, read as D ≥ 0.6 × the "
        "diagonal (8.49 m: through a central doorway into the bottom-right quadrant, as Figure 4's)",
        "reproduced if at least half of each algorithm's runs are highly fit by the paper's generation "
        "(Pitt1 4, Mich1 37); contradicted if either's 95 % CI lies wholly below one half",
        {"pitt1": role("pitt1", OPEN), "mich1": role("mich1", OPEN)}, highly_fit_timing,
    ),
    Claim(
        "C4a", "§5",
        "in neither case had the rules acquired the ability to deal with closed-in environments. [...] In "
        "fact this problem was never surmounted despite 20 repetitions of these experiments on each "
        "architecture.",
        "each warehouse/open run's best-ever rule set replayed from the closed start: adequate there",
        "reproduced if none is, per algorithm; contradicted if more than the paper's 0/20 (one-sided Fisher "
        "p < 0.05)",
        {"pitt1": role("pitt1", OPEN), "mich1": role("mich1", OPEN)}, closed_in_never_surmounted,
    ),
    Claim(
        "C4b", "§5",
        "This proved to be quite a lot harder for Mich1 than Pitt1.",
        "warehouse/closed: adequate runs, final best D, generations to adequate",
        "reproduced if Pitt1 is better on a measure (one-sided, p < 0.05) and Mich1 on none; contradicted "
        "if Mich1 is better on one",
        {"pitt1": role("pitt1", CLOSED_IN), "mich1": role("mich1", CLOSED_IN)}, harder_for_mich1,
    ),
    Claim(
        "C4c", "§5",
        "Figure 6 shows a trajectory generated by the best individual at only generation 8 of Pitt1. [...] "
        "The trajectory stops in the mid-left of the figure because the maximum time allocation was reached",
        f"warehouse/closed: Pitt1 runs whose generation-{SURVIVAL_GENERATION} best rule set lasted the whole "
        "200 s trial",
        "reproduced if at least half did (the paper's example as typical); contradicted if the 95 % CI lies "
        "wholly below one half",
        {"pitt1": role("pitt1", CLOSED_IN)}, generation8_survives,
    ),
    Claim(
        "C4d", "§5",
        "In this run performance did not improve significantly over the next 156 generations, and this was "
        "typical for this architecture when presented with this kind of problem.",
        "warehouse/closed, Mich1: each run's generation best D at generation 44 and at its last; the "
        f"plateau's level against the fit level ({FIT}; Figure 7's Mich1 investigates about as well as "
        "Pitt1, §6)",
        "contradicted if the last is higher (one-sided Wilcoxon p < 0.05); reproduced if not and the median "
        "last D reaches the fit level; not reproduced if the plateau lies below it",
        {"mich1": role("mich1", CLOSED_IN)}, plateau_after_44,
    ),
    Claim(
        "C5", "§6",
        "Pitt1's ability to retain the schema required for more complex problems as the optimisation process "
        "proceeded, gave it a distinct advantage under more complex circumstances.",
        "final best D on both warehouse starts",
        "reproduced if Pitt1's is higher on both (one-sided MWU p < 0.05); contradicted if Mich1's is higher "
        "on either",
        {
            "pitt1-open": role("pitt1", OPEN), "mich1-open": role("mich1", OPEN),
            "pitt1-closed": role("pitt1", CLOSED_IN), "mich1-closed": role("mich1", CLOSED_IN),
        },
        pitt1_advantage,
    ),
    Claim(
        "P1", "§5",
        "Reducing the rule set size caused incremental reduction in convergence performance and quality of "
        "the best individual.",
        "warehouse/closed, Pitt1 with 50, 25, 10 rules: adequate share, median final best D; 10 against 50",
        "reproduced if neither rises as rules drop and 10 rules are worse than 50 on a measure (one-sided, "
        "p < 0.05); contradicted if better on one",
        {
            "rules-50": role("pitt1", CLOSED_IN), "rules-25": role("pitt1", CLOSED_IN, rules=25),
            "rules-10": role("pitt1", CLOSED_IN, rules=10),
        },
        smaller_rule_sets,
    ),
    Claim(
        "P2", "§5",
        "Increasing it did not yield linear improvements in performance of the algorithm, indicating that, "
        'for these problems, there was a "knee" characteristic to the curve of performance against rule set '
        "size.",
        "warehouse/closed, Pitt1 with 25, 50, 100 rules: gains in median final best D",
        "reproduced if 25→50 gains and 50→100 gains less; contradicted if 50→100 gains as much and 100 beats "
        "50 (one-sided MWU p < 0.05); untestable here on a floor",
        {
            "rules-25": role("pitt1", CLOSED_IN, rules=25), "rules-50": role("pitt1", CLOSED_IN),
            "rules-100": role("pitt1", CLOSED_IN, rules=100),
        },
        knee,
    ),
    Claim(
        "P3", "§5",
        "Decreasing the population size down to just 10 individuals still allowed sporadic convergence on "
        "good performance rules sets",
        "warehouse/closed, Pitt1 population 10: adequate runs",
        "reproduced if some but at most half are; contradicted if none is",
        {"population-10": role("pitt1", CLOSED_IN, population=10)}, sporadic_population_10,
    ),
    Claim(
        "P4", "§5",
        "quadrupling this parameter value to 200 did not seem to give significantly improved performance.",
        "warehouse/closed, Pitt1 population 200 against 40: performance per generation (adequate runs, final "
        "best D, generations to adequate); trials to adequate beside it",
        "contradicted if 200 is better on a testable measure (one-sided, p < 0.05); untestable here if none "
        "is testable; reproduced otherwise",
        {"population-200": role("pitt1", CLOSED_IN, population=200), "paper": role("pitt1", CLOSED_IN)},
        _no_gain("population-200", "paper"),
    ),
    Claim(
        "P5", "§5",
        "Reducing the number of rules used as parents for the next generation made convergence performance "
        "more volatile across repeated trials",
        "warehouse/closed, Mich1 25 against 50 parents: spread (IQR) of final best D",
        "reproduced if wider (Brown–Forsythe p < 0.05); contradicted if narrower; untestable here on a floor",
        {"parents-25": role("mich1", CLOSED_IN, parents=25), "paper": role("mich1", CLOSED_IN)},
        more_volatile,
    ),
    Claim(
        "P6", "§5",
        "doubling this number did not give significant improvement",
        "warehouse/closed, Mich1 100 against 50 parents: adequate runs, final best D, generations to "
        "adequate",
        "contradicted if 100 is better on a testable measure (one-sided, p < 0.05); untestable here if none "
        "is testable (e.g. both on a floor); reproduced otherwise",
        {"parents-100": role("mich1", CLOSED_IN, parents=100), "paper": role("mich1", CLOSED_IN)},
        _no_gain("parents-100", "paper"),
    ),
    Claim(
        "P7", "§5",
        "Halving the population size was detrimental to performance in all cases",
        "warehouse/closed, Mich1 100 against 200 rules: adequate runs, final best D, generations to adequate",
        "reproduced if 100 is worse on a measure (one-sided, p < 0.05) and better on none; contradicted if "
        "better on one; untestable here if no measure is testable",
        {"rules-100": role("mich1", CLOSED_IN, rules=100), "paper": role("mich1", CLOSED_IN)}, detrimental,
    ),
    Claim(
        "P8", "§5",
        'Doubling this parameter did slightly improve performance in the "initially closed in warehouse" '
        "environment, but gave significantly less than linear improvement.",
        "warehouse/closed, Mich1 400 against 200 rules: adequate runs, final best D, generations to adequate",
        "reproduced if 400 is better on a measure (one-sided, p < 0.05), worse on none, and its median final "
        "best D gains less than the 200-rule median; contradicted if worse on one; untestable here if no "
        "measure is testable",
        {"rules-400": role("mich1", CLOSED_IN, rules=400), "paper": role("mich1", CLOSED_IN)},
        slight_improvement,
    ),
)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Choosing and judging the claims for an experiment.


def _arm_for(r: Role, arms: dict[str, ArmFigures], credit: str | None) -> ArmFigures | None:
    return next(
        (a for a in arms.values() if r.matches(a) and (r.algorithm != "mich1" or a.credit == credit)), None
    )


def judge_claim(claim: Claim, arms: dict[str, ArmFigures], credit: str | None = None) -> dict:
    """The claim's row: its record, the arms it used, and its verdict on them (Mich1 with ``credit``)."""
    chosen = {name: _arm_for(r, arms, credit) for name, r in claim.roles.items()}
    row = {
        "key": claim.key,
        "section": claim.section,
        "quote": claim.quote,
        "measures": claim.measures,
        "rule": claim.rule,
        "credit": credit,
        "arms": {name: None if a is None else a.name for name, a in chosen.items()},
    }
    missing = [
        claim.roles[n].describe() + (f" with credit {credit}" if claim.roles[n].algorithm == "mich1" else "")
        for n, a in chosen.items()
        if a is None
    ]
    empty = [a.name for a in chosen.values() if a is not None and not a.runs]
    if missing:
        verdict, measured = UNTESTED, "missing arm: " + "; ".join(missing)
    elif empty:
        verdict, measured = UNTESTED, "no finished runs: " + ", ".join(empty)
    else:
        verdict, measured = claim.judge(chosen)
    return {**row, "verdict": verdict, "measured": measured}


def chosen(claim: Claim, arms: dict[str, ArmFigures]) -> bool:
    """Whether an experiment with ``arms`` is about ``claim``: it holds one of the claim's arms and,
    if the claim varies a setting, one of the arms with that setting varied."""

    def holds(roles) -> bool:
        return any(r.matches(a) for r in roles for a in arms.values())

    varied = [r for r in claim.roles.values() if r.settings]
    return holds(claim.roles.values()) and (not varied or holds(varied))


def judge_all(arms: dict[str, ArmFigures], claims: Sequence[Claim] = CLAIMS) -> list[dict]:
    """Every claim :func:`chosen` for ``arms``, judged once per Mich1 credit they ran."""
    out = []
    for claim in claims:
        if not chosen(claim, arms):
            continue
        credits = {
            a.credit
            for r in claim.roles.values()
            if r.algorithm == "mich1"
            for a in arms.values()
            if r.matches(a)
        }
        for credit in sorted(credits) or [None]:
            out.append(judge_claim(claim, arms, credit))
    return out
