"""The paper's claims (Pipe & Carse, abstract, §5 and §6) as data, each with a judge.

A :class:`Claim` is its section, the paper's exact words, what is measured, the
rule that decides the verdict, the arms it needs (:class:`Role`: an algorithm on
a maze from a start, with the engine settings the claim varies; unnamed ones at
Tables 2 and 3's values) and its judge (:mod:`coordinator.results.judges`): a
pure function from those arms' :class:`~coordinator.results.summary.ArmFigures`
to (verdict, measured figures).

:func:`judge_all` picks the claims by the arms an experiment has (:func:`chosen`):
a claim one of whose arms the experiment holds (for a claim that varies a
setting, one of those varied) is judged; one it holds only some of is
*untested*, naming the arms missing. A claim with Mich1 arms is judged once for
each Mich1 credit the experiment ran.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from coordinator.results import judges as J
from coordinator.results.judges import UNTESTED, Judge
from coordinator.results.summary import SURVIVAL_GENERATION, ArmFigures

PAPER_SETTINGS = {"pitt1": {"population": 40, "rules": 50}, "mich1": {"rules": 200, "parents": 50}}
"""Tables 2 and 3: the settings of an arm a claim needs, unless the claim varies them."""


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
FIT = "the D of an adequate trial, 0.4 × the maze's diagonal"

CLAIMS: tuple[Claim, ...] = (
    Claim(
        "C1a", "§5",
        "Either of the two architectures were able to form good obstacle avoiding trajectories through "
        "this environment within 20 generations.",
        "corridor: runs adequate within 20 generations, per algorithm",
        "reproduced if at least half of each algorithm's runs are; contradicted if either's 95 % CI lies "
        "wholly below one half",
        BOTH_CORRIDOR, J.within_20_generations,
    ),
    Claim(
        "C1b", "§5",
        "Even here though, the superior global search of Pitt1 found adequate solutions in fewer generations",
        "corridor: generations to the first adequate trial (never = ∞)",
        "reproduced if Pitt1's are fewer (one-sided MWU p < 0.05); contradicted if Mich1's are",
        BOTH_CORRIDOR, J.fewer_generations,
    ),
    Claim(
        "C1c", "§5",
        "there was an adequate solution in the initial randomly selected population for this run, and this "
        "was not untypical for this architecture and this maze",
        "corridor: Pitt1 runs adequate at generation 0",
        "reproduced if at least a quarter are; contradicted if the 95 % CI lies wholly below a quarter",
        {"pitt1": role("pitt1", CORRIDOR)}, J.adequate_at_start,
    ),
    Claim(
        "C1d", "§5",
        "in approximately 80% of the experiments conducted to date on both architectures the population "
        "would converge on a good solution",
        "runs adequate in some generation over the three mazes, per algorithm",
        "reproduced if 0.8 lies in both algorithms' 95 % CIs; contradicted if outside either",
        ALL_MAZES, J.about_share(0.8, lambda r: r.adequate),
    ),
    Claim(
        "C1e", "§5",
        "In the other 20% of cases the population converged on a good solution, and then diverged again",
        "runs adequate in some generation and not in the last, over the three mazes, per algorithm",
        "reproduced if 0.2 lies in both algorithms' 95 % CIs; contradicted if outside either",
        ALL_MAZES, J.about_share(0.2, lambda r: r.lost_adequate),
    ),
    Claim(
        "C2", "abstract, §6",
        "In simpler environments Mich1 was typically able to find adequate solutions with significantly "
        "fewer fitness evaluations.",
        "corridor: trials to the first adequate trial (never = ∞)",
        "reproduced if Mich1's are fewer (one-sided MWU p < 0.05); contradicted if Pitt1's are",
        BOTH_CORRIDOR, J.fewer_trials,
    ),
    Claim(
        "C6a", "§5",
        "For both architectures, although there were normally less than 5 rules with large turning angles "
        "as output in the best individual",
        "corridor, best-ever rule set: distinct active rules with |θ| ≥ π/2 (duplicates shown)",
        "reproduced if each algorithm's median's 95 % CI lies below 5; contradicted if either lies wholly "
        "at 5 or more",
        BOTH_CORRIDOR, J.rule_counts("distinct_large_turn_rules", "large_turn_rules", 0, 4),
    ),
    Claim(
        "C6b", "§5",
        "typically 20 to 50 rules became active at some point in a trial",
        "corridor, best-ever rule set: distinct rules that fired above the cut-off (duplicates shown)",
        "reproduced if each algorithm's median's 95 % CI lies in 20..50; contradicted if either lies wholly "
        "outside",
        BOTH_CORRIDOR, J.rule_counts("distinct_active_rules", "active_rules", 20, 50),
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
        {"pitt1": role("pitt1", OPEN), "mich1": role("mich1", OPEN)}, J.highly_fit_timing,
    ),
    Claim(
        "C4a", "§5",
        "in neither case had the rules acquired the ability to deal with closed-in environments. [...] In "
        "fact this problem was never surmounted despite 20 repetitions of these experiments on each "
        "architecture.",
        "each warehouse/open run's best-ever rule set replayed from the closed start: adequate there",
        "reproduced if none is, per algorithm; contradicted if more than the paper's 0/20 (one-sided Fisher "
        "p < 0.05)",
        {"pitt1": role("pitt1", OPEN), "mich1": role("mich1", OPEN)}, J.closed_in_never_surmounted,
    ),
    Claim(
        "C4b", "§5",
        "This proved to be quite a lot harder for Mich1 than Pitt1.",
        "warehouse/closed: adequate runs, final best D, generations to adequate",
        "reproduced if Pitt1 is better on a measure (one-sided, p < 0.05) and Mich1 on none; contradicted "
        "if Mich1 is better on one",
        {"pitt1": role("pitt1", CLOSED_IN), "mich1": role("mich1", CLOSED_IN)}, J.harder_for_mich1,
    ),
    Claim(
        "C4c", "§5",
        "Figure 6 shows a trajectory generated by the best individual at only generation 8 of Pitt1. [...] "
        "The trajectory stops in the mid-left of the figure because the maximum time allocation was reached",
        f"warehouse/closed: Pitt1 runs whose generation-{SURVIVAL_GENERATION} best rule set lasted the whole "
        "200 s trial",
        "reproduced if at least half did (the paper's example as typical); contradicted if the 95 % CI lies "
        "wholly below one half",
        {"pitt1": role("pitt1", CLOSED_IN)}, J.generation8_survives,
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
        {"mich1": role("mich1", CLOSED_IN)}, J.plateau_after_44,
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
        J.pitt1_advantage,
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
        J.smaller_rule_sets,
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
        J.knee,
    ),
    Claim(
        "P3", "§5",
        "Decreasing the population size down to just 10 individuals still allowed sporadic convergence on "
        "good performance rules sets",
        "warehouse/closed, Pitt1 population 10: adequate runs",
        "reproduced if some but at most half are; contradicted if none is",
        {"population-10": role("pitt1", CLOSED_IN, population=10)}, J.sporadic_population_10,
    ),
    Claim(
        "P4", "§5",
        "quadrupling this parameter value to 200 did not seem to give significantly improved performance.",
        "warehouse/closed, Pitt1 population 200 against 40: performance per generation (adequate runs, final "
        "best D, generations to adequate); trials to adequate beside it",
        "contradicted if 200 is better on a testable measure (one-sided, p < 0.05); untestable here if none "
        "is testable; reproduced otherwise",
        {"population-200": role("pitt1", CLOSED_IN, population=200), "paper": role("pitt1", CLOSED_IN)},
        J.no_gain("population-200", "paper"),
    ),
    Claim(
        "P5", "§5",
        "Reducing the number of rules used as parents for the next generation made convergence performance "
        "more volatile across repeated trials",
        "warehouse/closed, Mich1 25 against 50 parents: spread (IQR) of final best D",
        "reproduced if wider (Brown–Forsythe p < 0.05); contradicted if narrower; untestable here on a floor",
        {"parents-25": role("mich1", CLOSED_IN, parents=25), "paper": role("mich1", CLOSED_IN)},
        J.more_volatile,
    ),
    Claim(
        "P6", "§5",
        "doubling this number did not give significant improvement",
        "warehouse/closed, Mich1 100 against 50 parents: adequate runs, final best D, generations to "
        "adequate",
        "contradicted if 100 is better on a testable measure (one-sided, p < 0.05); untestable here if none "
        "is testable (e.g. both on a floor); reproduced otherwise",
        {"parents-100": role("mich1", CLOSED_IN, parents=100), "paper": role("mich1", CLOSED_IN)},
        J.no_gain("parents-100", "paper"),
    ),
    Claim(
        "P7", "§5",
        "Halving the population size was detrimental to performance in all cases",
        "warehouse/closed, Mich1 100 against 200 rules: adequate runs, final best D, generations to adequate",
        "reproduced if 100 is worse on a measure (one-sided, p < 0.05) and better on none; contradicted if "
        "better on one; untestable here if no measure is testable",
        {"rules-100": role("mich1", CLOSED_IN, rules=100), "paper": role("mich1", CLOSED_IN)}, J.detrimental,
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
        J.slight_improvement,
    ),
)  # fmt: skip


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
