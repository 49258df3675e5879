"""The paper's claims (§5, §6) set against an experiment's measurements, for the built-in specs.

Each claim is quoted, measured on the arms of ``paper`` or ``paper-params``, and
given a verdict by the rule it states: *reproduced*, *not reproduced* (the data
neither support nor contradict it at the stated level), or *contradicted*.
Significance is two-sided p < 0.05 (Fisher's exact, Mann–Whitney U, Wilcoxon
signed-rank, Brown–Forsythe); fractions carry Clopper–Pearson 95 % CIs. A claim
whose arms have no finished runs is *untested*.
"""

from __future__ import annotations

import json
import math

import numpy as np
from scipy import stats

from coordinator.results.report import proportion_ci
from shared.sim import is_adequate, run_trial

ALPHA = 0.05
REPRODUCED, NOT_REPRODUCED, CONTRADICTED, UNTESTED = (
    "reproduced",
    "not reproduced",
    "contradicted",
    "untested",
)


def _claim(section: str, quote: str, measured: str, rule: str, verdict: str) -> dict:
    return {"section": section, "quote": quote, "measured": measured, "rule": rule, "verdict": verdict}


def _m(x: float | None, unit: str = "") -> str:
    return "never (median)" if x is None else f"{x:.3g}{unit}"


def _frac(k: int, n: int) -> str:
    lo, hi = proportion_ci(k, n)
    return f"{k}/{n} (95 % CI {lo:.2f}–{hi:.2f})"


def _lower(a: list[float], b: list[float]) -> tuple[int, float]:
    """(-1, p) if a tends lower than b, (+1, p) if higher, (0, 1) with no difference (two-sided MWU)."""
    if not a or not b or len(set(a) | set(b)) == 1:
        return 0, 1.0
    res = stats.mannwhitneyu(a, b, alternative="two-sided")
    half = len(a) * len(b) / 2
    return (-1 if res.statistic < half else 1 if res.statistic > half else 0), float(res.pvalue)


def _direction(sign: int, p: float, wanted: int) -> str:
    """reproduced: significant in the wanted direction; contradicted: significant against it."""
    if p < ALPHA and sign == wanted:
        return REPRODUCED
    if p < ALPHA and sign == -wanted:
        return CONTRADICTED
    return NOT_REPRODUCED


def _runs(arms: dict, name: str) -> list:
    arm = arms.get(name)
    return arm.runs if arm is not None else []


def _adequate(runs: list) -> int:
    return sum(math.isfinite(r.generations_to_adequate) for r in runs)


def _median(values) -> float | None:
    values = list(values)
    if not values:
        return None
    m = float(np.median(values))
    return m if math.isfinite(m) else None


def _fisher_p(a: list, b: list) -> float:
    ka, kb = _adequate(a), _adequate(b)
    return float(stats.fisher_exact([[ka, len(a) - ka], [kb, len(b) - kb]])[1])


def paper_claims(arms: dict) -> list[dict]:
    """§5 and §6 on the ``paper`` experiment's six arms."""
    out = []
    p1c, m1c = _runs(arms, "pitt1-corridor"), _runs(arms, "mich1-corridor")
    p1o, m1o = _runs(arms, "pitt1-warehouse-open"), _runs(arms, "mich1-warehouse-open")
    p1x, m1x = _runs(arms, "pitt1-warehouse-closed"), _runs(arms, "mich1-warehouse-closed")
    pitt1, mich1 = p1c + p1o + p1x, m1c + m1o + m1x

    q = (
        "Either of the two architectures were able to form good obstacle avoiding trajectories "
        "through this environment within 20 generations."
    )
    rule = (
        "corridor: reproduced if at least half the runs of each algorithm are adequate within 20 "
        "generations; contradicted if either algorithm's 95 % CI lies wholly below one half"
    )
    if p1c and m1c:
        within = {
            n: (sum(r.generations_to_adequate <= 20 for r in rs), len(rs))
            for n, rs in (("Pitt1", p1c), ("Mich1", m1c))
        }
        measured = "; ".join(f"{n} {_frac(k, t)}" for n, (k, t) in within.items())
        if all(k / t >= 0.5 for k, t in within.values()):
            verdict = REPRODUCED
        elif any(proportion_ci(k, t)[1] < 0.5 for k, t in within.values()):
            verdict = CONTRADICTED
        else:
            verdict = NOT_REPRODUCED
        out.append(_claim("§5", q, measured, rule, verdict))
    else:
        out.append(_claim("§5", q, "—", rule, UNTESTED))

    q = "Even here though, the superior global search of Pitt1 found adequate solutions in fewer generations"
    rule = (
        "corridor, generations to first adequate (never = ∞): reproduced if Pitt1's are lower "
        "(MWU p < 0.05); contradicted if Mich1's are lower (p < 0.05)"
    )
    if p1c and m1c:
        sign, p = _lower([r.generations_to_adequate for r in p1c], [r.generations_to_adequate for r in m1c])
        measured = (
            f"median Pitt1 {_m(_median(r.generations_to_adequate for r in p1c))}, "
            f"Mich1 {_m(_median(r.generations_to_adequate for r in m1c))} generations; MWU p = {p:.2g}"
        )
        out.append(_claim("§5", q, measured, rule, _direction(sign, p, -1)))
    else:
        out.append(_claim("§5", q, "—", rule, UNTESTED))

    q = (
        "there was an adequate solution in the initial randomly selected population for this run, and "
        "this was not untypical for this architecture and this maze"
    )
    rule = (
        "Pitt1 on the corridor, adequate at generation 0: reproduced if at least a quarter of the runs are; "
        "contradicted if the 95 % CI lies wholly below a quarter"
    )
    if p1c:
        k = sum(r.generations_to_adequate == 1 for r in p1c)
        verdict = (
            REPRODUCED
            if k / len(p1c) >= 0.25
            else CONTRADICTED
            if proportion_ci(k, len(p1c))[1] < 0.25
            else NOT_REPRODUCED
        )
        out.append(_claim("§5", q, _frac(k, len(p1c)), rule, verdict))
    else:
        out.append(_claim("§5", q, "—", rule, UNTESTED))

    q = (
        "in approximately 80% of the experiments conducted to date on both architectures the "
        "population would converge on a good solution"
    )
    rule = (
        "adequate runs over the three mazes, per algorithm: reproduced if 0.8 lies in both 95 % CIs; "
        "contradicted if it lies in neither"
    )
    out.append(
        _share_claim("§5", q, rule, pitt1, mich1, lambda r: math.isfinite(r.generations_to_adequate), 0.8)
    )

    q = "In the other 20% of cases the population converged on a good solution, and then diverged again"
    rule = (
        "runs that were adequate in some generation and not in the last, over the three mazes, per "
        "algorithm: reproduced if 0.2 lies in both 95 % CIs; contradicted if it lies in neither"
    )
    out.append(_share_claim("§5", q, rule, pitt1, mich1, lambda r: r.lost_adequate, 0.2))

    q = (
        "Each generation, Pitt1 runs a robot through the maze 50 times in order to evaluate the fitness "
        "of each rule set. Mich1, by comparison, only runs a single robot trial per generation."
    )
    rule = (
        "corridor, trials to first adequate (never = ∞): reproduced if Mich1's are lower (MWU p < 0.05); "
        "contradicted if Pitt1's are lower (p < 0.05)"
    )
    if p1c and m1c:
        sign, p = _lower([r.trials_to_adequate for r in m1c], [r.trials_to_adequate for r in p1c])
        measured = (
            f"median Mich1 {_m(_median(r.trials_to_adequate for r in m1c))}, "
            f"Pitt1 {_m(_median(r.trials_to_adequate for r in p1c))} trials; MWU p = {p:.2g}"
        )
        out.append(_claim("§5, §6", q, measured, rule, _direction(sign, p, -1)))
    else:
        out.append(_claim("§5, §6", q, "—", rule, UNTESTED))

    both = {"Pitt1": p1c, "Mich1": m1c}
    q = "there were normally less than 5 rules with large turning angles as output in the best individual"
    rule = (
        "corridor, best-ever rule set, active rules with |θ| ≥ π/2: reproduced if each algorithm's median "
        "is below 5; contradicted if each algorithm's lower quartile is 5 or more"
    )
    out.append(_range_claim("§5", q, rule, both, lambda r: r.large_turn_rules, None, 5))
    q = "typically 20 to 50 rules became active at some point in a trial"
    rule = (
        "corridor, best-ever rule set, rules that fired above the cut-off: reproduced if each algorithm's "
        "median lies in 20..50; contradicted if each algorithm's interquartile range lies wholly outside"
    )
    out.append(_range_claim("§5", q, rule, both, lambda r: r.active_rules, 20, 50))

    q = (
        "in neither case had the rules acquired the ability to deal with closed-in environments. [...] "
        "In fact this problem was never surmounted despite 20 repetitions of these experiments on each "
        "architecture."
    )
    rule = (
        "each warehouse/open run's best-ever rule set, replayed from the closed start: reproduced if none "
        "is adequate there; contradicted otherwise"
    )
    if p1o or m1o:
        counts = {}
        for label, name in (("Pitt1", "pitt1-warehouse-open"), ("Mich1", "mich1-warehouse-open")):
            if name in arms and arms[name].runs:
                counts[label] = (_closed_start_adequate(arms[name]), len(arms[name].runs))
        measured = "; ".join(f"{n} {k}/{t} adequate from the closed start" for n, (k, t) in counts.items())
        verdict = REPRODUCED if all(k == 0 for k, _ in counts.values()) else CONTRADICTED
        out.append(_claim("§5", q, measured, rule, verdict))
    else:
        out.append(_claim("§5", q, "—", rule, UNTESTED))

    q = "This proved to be quite a lot harder for Mich1 than Pitt1."
    rule = (
        "warehouse/closed: reproduced if Pitt1 is better in adequate runs (Fisher p < 0.05) or final best D "
        "(MWU p < 0.05) and worse in neither; contradicted if Mich1 is better in either (p < 0.05)"
    )
    if p1x and m1x:
        p_f = _fisher_p(p1x, m1x)
        f_sign = np.sign(_adequate(p1x) / len(p1x) - _adequate(m1x) / len(m1x))
        d_sign, p_d = _lower([r.best_distance for r in p1x], [r.best_distance for r in m1x])
        better = [(f_sign, p_f), (d_sign, p_d)]
        if any(s < 0 and p < ALPHA for s, p in better):
            verdict = CONTRADICTED
        elif any(s > 0 and p < ALPHA for s, p in better):
            verdict = REPRODUCED
        else:
            verdict = NOT_REPRODUCED
        measured = (
            f"adequate Pitt1 {_frac(_adequate(p1x), len(p1x))}, Mich1 {_frac(_adequate(m1x), len(m1x))}, "
            f"Fisher p = {p_f:.2g}; final best D median Pitt1 "
            f"{_m(_median(r.best_distance for r in p1x), ' m')}, "
            f"Mich1 {_m(_median(r.best_distance for r in m1x), ' m')}, MWU p = {p_d:.2g}"
        )
        out.append(_claim("§5", q, measured, rule, verdict))
    else:
        out.append(_claim("§5", q, "—", rule, UNTESTED))

    q = (
        "In this run performance did not improve significantly over the next 156 generations, and this "
        "was typical for this architecture when presented with this kind of problem."
    )
    rule = (
        "Mich1 on warehouse/closed, each run's generation best D at generation 44 against its last "
        "generation: contradicted if the last is higher (Wilcoxon signed-rank p < 0.05); reproduced otherwise"
    )
    late = [r for r in m1x if len(r.records) > 44]
    if late:
        at44 = [r.records[44]["best_distance"] for r in late]
        last = [r.records[-1]["best_distance"] for r in late]
        diff = np.subtract(last, at44)
        p = 1.0 if not np.any(diff) else float(stats.wilcoxon(last, at44).pvalue)
        verdict = CONTRADICTED if p < ALPHA and np.median(diff) > 0 else REPRODUCED
        measured = (
            f"median best D {np.median(at44):.2f} m at generation 44, {np.median(last):.2f} m at the last; "
            f"Wilcoxon p = {p:.2g} ({len(late)} runs)"
        )
        out.append(_claim("§5", q, measured, rule, verdict))
    else:
        out.append(_claim("§5", q, "—", rule, UNTESTED))

    q = (
        "Pitt1's ability to retain the schema required for more complex problems as the optimisation "
        "process proceeded, gave it a distinct advantage under more complex circumstances."
    )
    rule = (
        "final best D on both warehouse starts: reproduced if Pitt1's is higher on both (MWU p < 0.05); "
        "contradicted if Mich1's is higher on either (p < 0.05)"
    )
    if p1o and m1o and p1x and m1x:
        tests = [
            _lower([r.best_distance for r in a], [r.best_distance for r in b])
            for a, b in ((p1o, m1o), (p1x, m1x))
        ]
        if any(s < 0 and p < ALPHA for s, p in tests):
            verdict = CONTRADICTED
        elif all(s > 0 and p < ALPHA for s, p in tests):
            verdict = REPRODUCED
        else:
            verdict = NOT_REPRODUCED
        measured = "; ".join(
            f"{where}: Pitt1 {_m(_median(r.best_distance for r in a), ' m')}, Mich1 "
            f"{_m(_median(r.best_distance for r in b), ' m')}, MWU p = {p:.2g}"
            for where, a, b, (_, p) in (("open", p1o, m1o, tests[0]), ("closed", p1x, m1x, tests[1]))
        )
        out.append(_claim("§6", q, measured, rule, verdict))
    else:
        out.append(_claim("§6", q, "—", rule, UNTESTED))
    return out


def _share_claim(section, quote, rule, pitt1, mich1, counted, value) -> dict:
    if not pitt1 or not mich1:
        return _claim(section, quote, "—", rule, UNTESTED)
    parts, inside = [], []
    for label, runs in (("Pitt1", pitt1), ("Mich1", mich1)):
        k = sum(bool(counted(r)) for r in runs)
        lo, hi = proportion_ci(k, len(runs))
        inside.append(lo <= value <= hi)
        parts.append(f"{label} {_frac(k, len(runs))}")
    verdict = REPRODUCED if all(inside) else CONTRADICTED if not any(inside) else NOT_REPRODUCED
    return _claim(section, quote, "; ".join(parts), rule, verdict)


def _range_claim(section, quote, rule, groups: dict, value, low, high) -> dict:
    """A claim that a count lies in [low, high] (low None: below high), judged per algorithm."""
    if not all(groups.values()):
        return _claim(section, quote, "—", rule, UNTESTED)
    parts, ok, out_of = [], [], []
    for label, runs in groups.items():
        q1, med, q3 = np.percentile([value(r) for r in runs], [25, 50, 75])
        if low is None:
            ok.append(med < high)
            out_of.append(q1 >= high)
        else:
            ok.append(low <= med <= high)
            out_of.append(q3 < low or q1 > high)
        parts.append(f"{label} median {med:g} (IQR {q1:g}–{q3:g})")
    verdict = REPRODUCED if all(ok) else CONTRADICTED if all(out_of) else NOT_REPRODUCED
    return _claim(section, quote, "; ".join(parts), rule, verdict)


def _closed_start_adequate(arm) -> int:
    """How many of the arm's best-ever rule sets are adequate when replayed from the closed start."""
    c = arm.config
    count = 0
    for run in arm.runs:
        best = json.loads((arm.runs_dir / run.run / "best.json").read_text())
        rules = np.asarray(best["rules"], dtype=int)
        result = run_trial(
            rules, c.maze, start="closed", seed=best["trial"]["seed"], robot=c.robot, fuzzy=c.fuzzy,
            max_steps=c.trial.max_steps,
        )  # fmt: skip
        count += is_adequate(result, c.maze, c.trial.max_steps, c.trial.adequate_fraction)
    return count


def params_claims(arms: dict) -> list[dict]:
    """§5's parameter paragraph on the ``paper-params`` experiment's arms (warehouse/closed)."""
    out = []
    d = {name: [r.best_distance for r in a.runs] for name, a in arms.items()}
    med = {name: _median(v) for name, v in d.items()}
    runs = {name: a.runs for name, a in arms.items()}

    def have(*names):
        if all(runs.get(n) for n in names):
            return True
        out.append(_claim("§5", q, "—", rule, UNTESTED))
        return False

    def frac(name):
        return _frac(_adequate(runs[name]), len(runs[name]))

    q = (
        "Reducing the rule set size caused incremental reduction in convergence performance and "
        "quality of the best individual."
    )
    rule = (
        "Pitt1, 50 → 25 → 10 rules: reproduced if adequate fraction and median final best D never rise as "
        "rules drop and 10 is worse than 50 (Fisher or MWU p < 0.05); contradicted if 10 is better than 50 "
        "(p < 0.05)"
    )
    names = ("pitt1-paper", "pitt1-rules-25", "pitt1-rules-10")
    if have(*names):
        fr = [_adequate(runs[n]) / len(runs[n]) for n in names]
        ds = [med[n] for n in names]
        monotone = fr[0] >= fr[1] >= fr[2] and ds[0] >= ds[1] >= ds[2]
        sign, p_d = _lower(d["pitt1-rules-10"], d["pitt1-paper"])
        p_f = _fisher_p(runs["pitt1-rules-10"], runs["pitt1-paper"])
        worse = (sign < 0 and p_d < ALPHA) or (fr[2] < fr[0] and p_f < ALPHA)
        better = (sign > 0 and p_d < ALPHA) or (fr[2] > fr[0] and p_f < ALPHA)
        verdict = CONTRADICTED if better else REPRODUCED if monotone and worse else NOT_REPRODUCED
        measured = (
            "; ".join(
                f"{r} rules: adequate {frac(n)}, best D {_m(med[n], ' m')}"
                for r, n in zip((50, 25, 10), names)
            )
            + f"; 10 vs 50: Fisher p = {p_f:.2g}, MWU p = {p_d:.2g}"
        )
        out.append(_claim("§5", q, measured, rule, verdict))

    q = (
        "Increasing it did not yield linear improvements in performance of the algorithm, indicating "
        'that, for these problems, there was a "knee" characteristic'
    )
    rule = (
        "Pitt1 median final best D: reproduced if the gain from 50 to 100 rules is smaller than from 25 to "
        "50; contradicted if larger and 100 beats 50 (MWU p < 0.05)"
    )
    if have("pitt1-rules-25", "pitt1-paper", "pitt1-rules-100"):
        g1 = med["pitt1-paper"] - med["pitt1-rules-25"]
        g2 = med["pitt1-rules-100"] - med["pitt1-paper"]
        sign, p = _lower(d["pitt1-rules-100"], d["pitt1-paper"])
        verdict = REPRODUCED if g2 < g1 else CONTRADICTED if sign > 0 and p < ALPHA else NOT_REPRODUCED
        measured = f"gain 25→50 rules {g1:+.2f} m, 50→100 rules {g2:+.2f} m; 100 vs 50 MWU p = {p:.2g}"
        out.append(_claim("§5", q, measured, rule, verdict))

    q = (
        "Decreasing the population size down to just 10 individuals still allowed sporadic "
        "convergence on good performance rules sets"
    )
    rule = (
        "Pitt1 population 10: reproduced if some but at most half the runs reach adequate; "
        "contradicted if none does"
    )
    if have("pitt1-population-10"):
        k, n = _adequate(runs["pitt1-population-10"]), len(runs["pitt1-population-10"])
        verdict = REPRODUCED if 0 < k <= n / 2 else CONTRADICTED if k == 0 else NOT_REPRODUCED
        out.append(_claim("§5", q, f"adequate {frac('pitt1-population-10')}", rule, verdict))

    out += _no_gain(
        "quadrupling this parameter value to 200 did not seem to give significantly improved performance.",
        "Pitt1 population 200 against 40",
        "pitt1-population-200",
        "pitt1-paper",
        runs,
        d,
        med,
    )

    q = (
        "Reducing the number of rules used as parents for the next generation made convergence "
        "performance more volatile across repeated trials"
    )
    rule = (
        "Mich1 25 against 50 parents, spread of final best D over runs: reproduced if the IQR is larger "
        "and Brown–Forsythe p < 0.05; contradicted if it is smaller and p < 0.05"
    )
    if have("mich1-parents-25", "mich1-paper"):
        iqr = {
            n: float(np.subtract(*np.percentile(d[n], [75, 25]))) for n in ("mich1-parents-25", "mich1-paper")
        }
        p = float(stats.levene(d["mich1-parents-25"], d["mich1-paper"], center="median").pvalue)
        wider = iqr["mich1-parents-25"] > iqr["mich1-paper"]
        verdict = (REPRODUCED if wider else CONTRADICTED) if p < ALPHA else NOT_REPRODUCED
        measured = (
            f"IQR of final best D: 25 parents {iqr['mich1-parents-25']:.2f} m, 50 parents "
            f"{iqr['mich1-paper']:.2f} m; Brown–Forsythe p = {p:.2g}"
        )
        out.append(_claim("§5", q, measured, rule, verdict))

    out += _no_gain(
        "doubling this number did not give significant improvement",
        "Mich1 100 against 50 parents",
        "mich1-parents-100",
        "mich1-paper",
        runs,
        d,
        med,
    )

    q = "Halving the population size was detrimental to performance in all cases"
    rule = (
        "Mich1 100 against 200 rules, final best D: reproduced if lower (MWU p < 0.05); contradicted if "
        "higher (p < 0.05)"
    )
    if have("mich1-rules-100", "mich1-paper"):
        sign, p = _lower(d["mich1-rules-100"], d["mich1-paper"])
        measured = (
            f"median {_m(med['mich1-rules-100'], ' m')} against {_m(med['mich1-paper'], ' m')}; "
            f"MWU p = {p:.2g}"
        )
        out.append(_claim("§5", q, measured, rule, _direction(sign, p, -1)))

    q = (
        'Doubling this parameter did slightly improve performance in the "initially closed in warehouse" '
        "environment, but gave significantly less than linear improvement."
    )
    rule = (
        "Mich1 400 against 200 rules, median final best D: reproduced if higher by less than it doubles; "
        "contradicted if lower (MWU p < 0.05)"
    )
    if have("mich1-rules-400", "mich1-paper"):
        gain = med["mich1-rules-400"] - med["mich1-paper"]
        sign, p = _lower(d["mich1-rules-400"], d["mich1-paper"])
        verdict = (
            REPRODUCED
            if 0 < gain < med["mich1-paper"]
            else CONTRADICTED
            if sign < 0 and p < ALPHA
            else NOT_REPRODUCED
        )
        measured = (
            f"median {_m(med['mich1-rules-400'], ' m')} against {_m(med['mich1-paper'], ' m')} "
            f"({gain:+.2f} m); MWU p = {p:.2g}"
        )
        out.append(_claim("§5", q, measured, rule, verdict))
    return out


def _no_gain(quote, what, a, b, runs, d, med) -> list[dict]:
    rule = (
        f"{what}: contradicted if better in adequate runs (Fisher p < 0.05) or final best D (MWU p < 0.05); "
        "reproduced otherwise"
    )
    if not (runs.get(a) and runs.get(b)):
        return [_claim("§5", quote, "—", rule, UNTESTED)]
    ka, kb = _adequate(runs[a]) / len(runs[a]), _adequate(runs[b]) / len(runs[b])
    p_f = _fisher_p(runs[a], runs[b])
    sign, p_d = _lower(d[a], d[b])
    better = (ka > kb and p_f < ALPHA) or (sign > 0 and p_d < ALPHA)
    measured = (
        f"adequate {_frac(_adequate(runs[a]), len(runs[a]))} against "
        f"{_frac(_adequate(runs[b]), len(runs[b]))}, "
        f"Fisher p = {p_f:.2g}; best D {_m(med[a], ' m')} against {_m(med[b], ' m')}, MWU p = {p_d:.2g}"
    )
    return [_claim("§5", quote, measured, rule, CONTRADICTED if better else REPRODUCED)]


def claims_for(experiment: str, arms: dict) -> list[dict] | None:
    """The claims table of the ``paper`` and ``paper-params`` experiments; None for any other."""
    if experiment == "paper":
        return paper_claims(arms)
    if experiment == "paper-params":
        return params_claims(arms)
    return None
