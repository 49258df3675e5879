"""The claims' judges on hand-made run summaries: every verdict each can give, and the readings that
must not flatter (a plateau that never learns, a gain that is noise, a floor, a ceiling)."""

from __future__ import annotations

import math

import pytest

from coordinator.results.claims import CLAIMS, PAPER_SETTINGS, judge_all
from coordinator.results.judges import CONTRADICTED, NOT_REPRODUCED, REPRODUCED, UNTESTABLE, UNTESTED
from coordinator.results.summary import ArmFigures, RunSummary, arm_figures
from coordinator.runs import experiment_spec

N = 20
INF = math.inf
FIT = {"corridor": 0.4 * math.hypot(4, 4), "warehouse": 0.4 * math.hypot(10, 10)}


def runs(n: int = N, **values) -> tuple[RunSummary, ...]:
    """n runs; each keyword a scalar for all runs or a list of n values. ``final``: the final best D
    (the generation bests are ``curve`` if given, else ``final`` alone)."""

    def at(key, i, default):
        v = values.get(key, default)
        return v[i] if isinstance(v, (list, tuple)) else v

    out = []
    for i in range(n):
        final = at("final", i, 1.0)
        curve = values.get("curve")
        gens = at("gens", i, INF)
        extra = {
            k: at(k, i, None)
            for k in (
                "active_rules", "distinct_active_rules", "large_turn_rules", "distinct_large_turn_rules",
                "lost_adequate", "closed_start_adequate", "survived_at_generation",
            )
            if k in values
        }  # fmt: skip
        out.append(
            RunSummary(
                run=f"r{i}",
                seed=i,
                generation_best=tuple(curve[i] if curve and isinstance(curve[0], list) else curve or [final]),
                generations_to_adequate=gens,
                trials_to_adequate=at("trials", i, gens),
                **extra,
            )
        )
    return tuple(out)


def arm(
    name: str, where: str, rs: tuple[RunSummary, ...], credit: str | None = "zcs", limit=None, **settings
):
    algorithm = name.split("-")[0]
    maze, start = where.split("/")
    base = dict(PAPER_SETTINGS[algorithm])
    base.update(settings)
    return ArmFigures(
        name=name,
        algorithm=algorithm,
        maze=maze,
        start=start,
        generation_limit=limit or (50 if algorithm == "pitt1" else 200),
        trials_per_generation=base.get("population", 1) if algorithm == "pitt1" else 1,
        fit_distance=FIT[maze],
        diagonal=FIT[maze] / 0.4,
        credit=credit if algorithm == "mich1" else None,
        settings=base,
        runs=rs,
    )


def verdicts(arms: list[ArmFigures], key: str) -> dict:
    """{credit: (verdict, measured)} of claim ``key`` on ``arms``."""
    rows = [r for r in judge_all({a.name: a for a in arms}) if r["key"] == key]
    assert rows, f"claim {key} not chosen"
    return {r["credit"]: (r["verdict"], r["measured"]) for r in rows}


def one(arms: list[ArmFigures], key: str) -> str:
    (v,) = verdicts(arms, key).values()
    return v[0]


def split(k: int, yes, no, n: int = N) -> list:
    return [yes] * k + [no] * (n - k)


# --- corridor: C1a, C1b, C1c, C2 --------------------------------------------------------------------


@pytest.mark.parametrize(
    "pitt1_gens, mich1_gens, expected",
    [
        (split(15, 3, INF), split(12, 18, INF), REPRODUCED),
        (split(15, 3, INF), split(10, 30, 18), REPRODUCED),  # 10 within 20 of 20: half
        (split(15, 3, INF), split(2, 18, INF), CONTRADICTED),  # CI wholly below one half
        (split(15, 3, INF), split(7, 18, INF), NOT_REPRODUCED),
    ],
)
def test_c1a_both_good_within_20_generations(pitt1_gens, mich1_gens, expected):
    arms = [
        arm("pitt1-c", "corridor/left", runs(gens=pitt1_gens)),
        arm("mich1-c", "corridor/left", runs(gens=mich1_gens)),
    ]
    assert one(arms, "C1a") == expected


def test_c1a_untested_when_runs_stop_before_20_generations():
    arms = [
        arm("pitt1-c", "corridor/left", runs(gens=3), limit=10),
        arm("mich1-c", "corridor/left", runs(gens=3)),
    ]
    verdict, measured = verdicts(arms, "C1a")["zcs"]
    assert verdict == UNTESTED and "stops at 10 generations" in measured


@pytest.mark.parametrize(
    "pitt1, mich1, expected",
    [
        (list(range(1, 21)), list(range(11, 31)), REPRODUCED),
        (list(range(11, 31)), list(range(1, 21)), CONTRADICTED),
        (list(range(1, 21)), list(range(2, 22)), NOT_REPRODUCED),
        ([INF] * N, [INF] * N, UNTESTABLE),
    ],
)
def test_c1b_pitt1_fewer_generations(pitt1, mich1, expected):
    arms = [
        arm("pitt1-c", "corridor/left", runs(gens=pitt1)),
        arm("mich1-c", "corridor/left", runs(gens=mich1)),
    ]
    assert one(arms, "C1b") == expected


@pytest.mark.parametrize("k, expected", [(5, REPRODUCED), (2, NOT_REPRODUCED), (0, CONTRADICTED)])
def test_c1c_adequate_in_the_initial_population(k, expected):
    arms = [arm("pitt1-c", "corridor/left", runs(gens=split(k, 1, 4)))]
    assert one(arms, "C1c") == expected


def test_c2_fewer_trials_holds_with_one_credit_and_is_contradicted_with_the_other():
    pitt1 = arm("pitt1-c", "corridor/left", runs(gens=3, trials=120))
    zcs = arm("mich1-zcs", "corridor/left", runs(gens=split(15, 19, INF)), credit="zcs")
    paper = arm("mich1-lit", "corridor/left", runs(gens=split(1, 141, INF)), credit="paper")
    by_credit = verdicts([pitt1, zcs, paper], "C2")
    assert by_credit["zcs"][0] == REPRODUCED and by_credit["paper"][0] == CONTRADICTED
    assert "a = Mich1" in by_credit["paper"][1] and "P(a > b) =" in by_credit["paper"][1]
    noise = arm("mich1-zcs", "corridor/left", runs(gens=list(range(110, 130))))
    assert one([pitt1, noise], "C2") == NOT_REPRODUCED


# --- pooled shares: C1d, C1e ------------------------------------------------------------------------


def _six(pitt1: dict, mich1: dict) -> list[ArmFigures]:
    return [
        arm(f"{alg}-{where.replace('/', '-')}", where, runs(**values))
        for alg, values in (("pitt1", pitt1), ("mich1", mich1))
        for where in ("corridor/left", "warehouse/open", "warehouse/closed")
    ]


@pytest.mark.parametrize(
    "k_pitt1, k_mich1, expected",
    [(16, 16, REPRODUCED), (20, 16, CONTRADICTED), (16, 8, CONTRADICTED)],
)
def test_c1d_about_80_percent_on_both(k_pitt1, k_mich1, expected):
    arms = _six({"gens": split(k_pitt1, 5, INF)}, {"gens": split(k_mich1, 5, INF)})
    assert one(arms, "C1d") == expected


def test_c1e_lost_adequate_about_20_percent():
    assert (
        one(_six({"lost_adequate": split(4, True, False)}, {"lost_adequate": split(4, True, False)}), "C1e")
        == REPRODUCED
    )
    assert (
        one(_six({"lost_adequate": split(12, True, False)}, {"lost_adequate": split(4, True, False)}), "C1e")
        == CONTRADICTED
    )


def test_pooled_claims_name_every_missing_maze():
    arms = [arm("pitt1-c", "corridor/left", runs(gens=3)), arm("mich1-c", "corridor/left", runs(gens=3))]
    verdict, measured = verdicts(arms, "C1d")["zcs"]
    assert verdict == UNTESTED
    assert "pitt1 on warehouse/open (population 40, rules 50)" in measured
    assert "mich1 on warehouse/closed (rules 200, parents 50) with credit zcs" in measured


# --- rule counts: C6a, C6b --------------------------------------------------------------------------


def _rules(pitt1: dict, mich1: dict) -> list[ArmFigures]:
    return [arm("pitt1-c", "corridor/left", runs(**pitt1)), arm("mich1-c", "corridor/left", runs(**mich1))]


def test_c6a_large_turns_wholly_outside_the_claimed_range_is_contradicted():
    # the paper-run's Pitt1: median 7.5, IQR 5.75-10: the median's CI lies wholly at 5 or more
    pitt1 = {"large_turn_rules": [5, 6, 6, 6, 6, 7, 7, 7, 7, 7, 8, 8, 8, 9, 9, 10, 10, 10, 11, 12]}
    pitt1["distinct_large_turn_rules"] = pitt1["large_turn_rules"]
    few = {"large_turn_rules": 2, "distinct_large_turn_rules": 2}
    assert one(_rules(pitt1, few), "C6a") == CONTRADICTED
    assert one(_rules(few, few), "C6a") == REPRODUCED
    straddle = {"large_turn_rules": list(range(20)), "distinct_large_turn_rules": [i % 8 for i in range(20)]}
    assert one(_rules(few, straddle), "C6a") == NOT_REPRODUCED


def test_c6_counts_distinct_rules_and_shows_the_duplicates():
    # 30 rules fired, but only 12 distinct: not 20..50 rules
    dup = {"active_rules": 30, "distinct_active_rules": 12}
    verdict, measured = verdicts(_rules(dup, dup), "C6b")["zcs"]
    assert verdict == CONTRADICTED
    assert "Pitt1 median 12 (95 % CI 12–12)" in measured and "duplicates median 18" in measured
    ok = {"active_rules": 30, "distinct_active_rules": 30}
    assert one(_rules(ok, ok), "C6b") == REPRODUCED


# --- warehouse: C3, C4a..C4d, C5 ---------------------------------------------------------------------


def _curve(first_fit: int | None, length: int = 60, level: float = 9.0) -> list[float]:
    # before: 6 m, above the adequate D (5.66 m) as a straight run east is, but not highly fit
    return [6.0 if first_fit is None or g < first_fit else level for g in range(length)]


def test_c3_highly_fit_by_the_papers_generations():
    def arms(pitt1_first, mich1_first):
        return [
            arm("pitt1-o", "warehouse/open", runs(curve=[_curve(g) for g in pitt1_first])),
            arm("mich1-o", "warehouse/open", runs(curve=[_curve(g) for g in mich1_first])),
        ]

    typical = [0, 1, 3, 4, 4, 4, 5, 6, 8, 9] * 2, [10, 20, 30, 37, 37, 40, 42, 45, 50, 55] * 2
    verdict, measured = verdicts(arms(*typical), "C3")["zcs"]
    assert verdict == REPRODUCED  # 6 m (adequate, not highly fit) from the start does not count
    assert "by generation 4 in 12/20" in measured and "by generation 37 in 10/20" in measured
    assert "8.49 m" in measured
    assert one(arms(typical[0], [None] * N), "C3") == CONTRADICTED  # Mich1 never highly fit
    assert one(arms(typical[0], [30, 35, 40, 45, 60] * 4), "C3") == NOT_REPRODUCED  # 8/20 by 37


@pytest.mark.parametrize(
    "pitt1, mich1, expected",
    [(0, 0, REPRODUCED), (0, 2, NOT_REPRODUCED), (0, 8, CONTRADICTED)],
)
def test_c4a_open_start_rule_sets_fail_from_the_closed_start(pitt1, mich1, expected):
    arms = [
        arm("pitt1-o", "warehouse/open", runs(closed_start_adequate=split(pitt1, True, False))),
        arm("mich1-o", "warehouse/open", runs(closed_start_adequate=split(mich1, True, False))),
    ]
    assert one(arms, "C4a") == expected


@pytest.mark.parametrize(
    "pitt1, mich1, expected",
    [
        ({"gens": split(19, 12, INF), "final": 12.0}, {"final": 1.41}, REPRODUCED),
        ({"final": 1.4}, {"gens": split(19, 12, INF), "final": 12.0}, CONTRADICTED),
        ({"final": 1.41}, {"final": 1.41}, UNTESTABLE),  # neither learns: a floor
        (
            {"final": [7.0 + 0.1 * i for i in range(N)]},
            {"final": [7.05 + 0.1 * i for i in range(N)]},
            NOT_REPRODUCED,
        ),
    ],
)
def test_c4b_harder_for_mich1_from_the_closed_start(pitt1, mich1, expected):
    arms = [
        arm("pitt1-x", "warehouse/closed", runs(**pitt1)),
        arm("mich1-x", "warehouse/closed", runs(**mich1)),
    ]
    assert one(arms, "C4b") == expected


@pytest.mark.parametrize("k, expected", [(12, REPRODUCED), (7, NOT_REPRODUCED), (3, CONTRADICTED)])
def test_c4c_generation_8_best_lasts_the_trial(k, expected):
    arms = [arm("pitt1-x", "warehouse/closed", runs(survived_at_generation=split(k, True, False)))]
    assert one(arms, "C4c") == expected


def test_c4c_untested_without_a_generation_8():
    verdict, measured = verdicts([arm("pitt1-x", "warehouse/closed", runs())], "C4c")[None]
    assert verdict == UNTESTED and "generation 8" in measured


def test_c4d_a_plateau_of_a_rule_set_that_never_learns_is_not_reproduced():
    never = arm("mich1-x", "warehouse/closed", runs(curve=[1.41] * 200))
    verdict, measured = verdicts([never], "C4d")["zcs"]
    assert verdict == NOT_REPRODUCED and "below it" in measured
    fit = arm(
        "mich1-x",
        "warehouse/closed",
        runs(curve=[[6.0 + 0.01 * ((g * i) % 7) for g in range(200)] for i in range(N)]),
    )
    assert one([fit], "C4d") == REPRODUCED
    rising = arm(
        "mich1-x", "warehouse/closed", runs(curve=[[2.0] * 45 + [7.0 + i * 0.01] * 155 for i in range(N)])
    )
    assert one([rising], "C4d") == CONTRADICTED
    short = arm("mich1-x", "warehouse/closed", runs(curve=[6.0] * 30), limit=30)
    assert one([short], "C4d") == UNTESTED


@pytest.mark.parametrize(
    "open_, closed, expected",
    [
        ((12.0, 5.0), (12.0, 1.4), REPRODUCED),
        ((12.0, 5.0), (1.4, 1.41), NOT_REPRODUCED),
        ((5.0, 12.0), (12.0, 1.4), CONTRADICTED),
    ],
)
def test_c5_pitt1_advantage_on_both_warehouse_starts(open_, closed, expected):
    def d(x):
        return [x + 0.01 * i for i in range(N)]

    arms = [
        arm("pitt1-o", "warehouse/open", runs(final=d(open_[0]))),
        arm("mich1-o", "warehouse/open", runs(final=d(open_[1]))),
        arm("pitt1-x", "warehouse/closed", runs(final=d(closed[0]))),
        arm("mich1-x", "warehouse/closed", runs(final=d(closed[1]))),
    ]
    assert one(arms, "C5") == expected


# --- paper-params: P1..P8 ---------------------------------------------------------------------------

X = "warehouse/closed"


def _spread(centre: float, step: float = 0.05) -> list[float]:
    return [centre + step * (i - N / 2) for i in range(N)]


@pytest.mark.parametrize(
    "d50, d25, d10, expected",
    [(12.0, 11.5, 8.0, REPRODUCED), (12.0, 12.5, 8.0, NOT_REPRODUCED), (8.0, 9.0, 12.0, CONTRADICTED)],
)
def test_p1_smaller_rule_sets(d50, d25, d10, expected):
    arms = [
        arm("pitt1-paper", X, runs(final=_spread(d50))),
        arm("pitt1-rules-25", X, runs(final=_spread(d25)), rules=25),
        arm("pitt1-rules-10", X, runs(final=_spread(d10)), rules=10),
    ]
    assert one(arms, "P1") == expected


@pytest.mark.parametrize(
    "d25, d50, d100, expected",
    [
        (11.0, 12.0, 12.1, REPRODUCED),
        (12.1, 12.0, 11.9, NOT_REPRODUCED),  # nothing rises from 25 to 50: no knee to see
        (10.0, 11.0, 13.0, CONTRADICTED),
        (1.4, 1.4, 1.41, UNTESTABLE),
    ],
)
def test_p2_knee(d25, d50, d100, expected):
    step = 0.01 if d50 < 2 else 0.05
    arms = [
        arm("pitt1-rules-25", X, runs(final=_spread(d25, step)), rules=25),
        arm("pitt1-paper", X, runs(final=_spread(d50, step))),
        arm("pitt1-rules-100", X, runs(final=_spread(d100, step)), rules=100),
    ]
    assert one(arms, "P2") == expected


@pytest.mark.parametrize("k, expected", [(9, REPRODUCED), (0, CONTRADICTED), (15, NOT_REPRODUCED)])
def test_p3_population_10_sporadic(k, expected):
    assert one([arm("pitt1-population-10", X, runs(gens=split(k, 20, INF)), population=10)], "P3") == expected


def test_p4_no_gain_reads_generations_beside_a_ceiling():
    paper = arm("pitt1-paper", X, runs(gens=split(19, 14, INF), final=12.4))
    # 20/20 against 19/20 is a ceiling, the final D equal: but generations to adequate are far fewer
    faster = arm(
        "pitt1-population-200", X, runs(gens=[8 + i % 3 for i in range(N)], final=12.4), population=200
    )
    verdict, measured = verdicts([paper, faster], "P4")[None]
    assert verdict == CONTRADICTED
    assert (
        "adequate 20/20" in measured and "(untestable here)" in measured and "trials to adequate" in measured
    )
    same = arm("pitt1-population-200", X, runs(gens=split(19, 14, INF), final=12.4), population=200)
    assert one([paper, same], "P4") == REPRODUCED
    all_in = arm("pitt1-paper", X, runs(gens=14, final=12.4))
    ceiling = arm("pitt1-population-200", X, runs(gens=14, final=12.4), population=200)
    # every run adequate at the same generation with the same D: only ties left, yet testable (MWU)
    assert one([all_in, ceiling], "P4") == REPRODUCED


def test_p6_no_gain_on_a_floor_is_untestable_not_reproduced():
    paper = arm("mich1-paper", X, runs(final=_spread(1.41, 0.001)))
    more = arm("mich1-parents-100", X, runs(final=_spread(1.47, 0.001)), parents=100)
    verdict, measured = verdicts([paper, more], "P6")["zcs"]
    assert verdict == UNTESTABLE and measured.count("untestable here") == 3
    learns = arm("mich1-paper", X, runs(gens=split(10, 50, INF), final=_spread(6.0)))
    better = arm("mich1-parents-100", X, runs(gens=split(18, 30, INF), final=_spread(9.0)), parents=100)
    assert one([learns, better], "P6") == CONTRADICTED


@pytest.mark.parametrize(
    "d_paper, d_parents25, expected",
    [
        ([6.0 + 0.01 * i for i in range(N)], [3.0 + 0.5 * i for i in range(N)], REPRODUCED),
        ([3.0 + 0.5 * i for i in range(N)], [6.0 + 0.01 * i for i in range(N)], CONTRADICTED),
        ([1.41] * N, [1.4 + 0.1 * (i % 3) for i in range(N)], UNTESTABLE),
    ],
)
def test_p5_fewer_parents_more_volatile(d_paper, d_parents25, expected):
    arms = [
        arm("mich1-paper", X, runs(final=d_paper)),
        arm("mich1-parents-25", X, runs(final=d_parents25), parents=25),
    ]
    assert one(arms, "P5") == expected


@pytest.mark.parametrize(
    "d_paper, d_half, expected",
    [(8.0, 4.0, REPRODUCED), (4.0, 8.0, CONTRADICTED), (6.0, 6.02, NOT_REPRODUCED), (1.41, 1.40, UNTESTABLE)],
)
def test_p7_halving_mich1_is_detrimental(d_paper, d_half, expected):
    step = 0.001 if d_paper < 2 else 0.05
    arms = [
        arm("mich1-paper", X, runs(final=_spread(d_paper, step))),
        arm("mich1-rules-100", X, runs(final=_spread(d_half, step)), rules=100),
    ]
    assert one(arms, "P7") == expected


def test_p8_a_slight_improvement_that_is_noise_is_not_reproduced():
    # +0.01 m at p = 0.56 on a floor (the paper-params run): untestable; off the floor: not reproduced
    floor = [
        arm("mich1-paper", X, runs(final=_spread(1.41, 0.002))),
        arm("mich1-rules-400", X, runs(final=_spread(1.42, 0.002)), rules=400),
    ]
    assert one(floor, "P8") == UNTESTABLE
    noise = [
        arm("mich1-paper", X, runs(final=_spread(6.0, 0.1))),
        arm("mich1-rules-400", X, runs(final=_spread(6.01, 0.1)), rules=400),
    ]
    verdict, measured = verdicts(noise, "P8")["zcs"]
    assert verdict == NOT_REPRODUCED and "+0.01 m" in measured
    slight = [
        arm("mich1-paper", X, runs(final=_spread(6.0, 0.05))),
        arm("mich1-rules-400", X, runs(final=_spread(7.0, 0.05)), rules=400),
    ]
    assert one(slight, "P8") == REPRODUCED
    worse = [
        arm("mich1-paper", X, runs(final=_spread(7.0, 0.05))),
        arm("mich1-rules-400", X, runs(final=_spread(6.0, 0.05)), rules=400),
    ]
    assert one(worse, "P8") == CONTRADICTED
    doubled = [
        arm("mich1-paper", X, runs(final=_spread(3.0, 0.05))),
        arm("mich1-rules-400", X, runs(final=_spread(7.0, 0.05)), rules=400),
    ]
    assert one(doubled, "P8") == NOT_REPRODUCED  # more than linear


# --- choosing the claims ----------------------------------------------------------------------------


def _spec_arms(name: str) -> dict[str, ArmFigures]:
    spec = experiment_spec.load(name)
    return {a.name: arm_figures(a.name, a.config(1), [RunSummary("r", 1, (1.0,))]) for a in spec.arms}


def test_every_claim_is_judged_on_the_builtin_specs_and_each_mich1_claim_for_both_credits():
    rows = judge_all(_spec_arms("paper")) + judge_all(_spec_arms("paper-params"))
    has_arms = {r["key"] for r in rows if not r["measured"].startswith("missing arm")}
    assert has_arms == {c.key for c in CLAIMS}
    paper = judge_all(_spec_arms("paper"))
    for claim in CLAIMS:
        if claim.key.startswith("C") and any(r.algorithm == "mich1" for r in claim.roles.values()):
            credits = {r["credit"] for r in paper if r["key"] == claim.key and "missing" not in r["measured"]}
            assert credits == {"paper", "zcs"}, claim.key


def test_claims_are_chosen_by_the_arms_not_the_experiments_name():
    arms = _spec_arms("paper-params")
    keys = {r["key"] for r in judge_all(arms)}
    assert {"P1", "P4", "P8", "C4b", "C4d"} <= keys and "C1a" not in keys  # no corridor arm
    c5 = next(r for r in judge_all(arms) if r["key"] == "C5")
    assert c5["verdict"] == UNTESTED and "pitt1 on warehouse/open" in c5["measured"]
    assert judge_all({"x": arm("pitt1-x", X, runs(), population=7)}) == []
    paper_keys = {r["key"] for r in judge_all(_spec_arms("paper"))}
    assert not any(k.startswith("P") for k in paper_keys)  # no varied setting in paper: no parameter claim


def test_a_claim_lists_its_quote_rule_and_arms():
    (row,) = [r for r in judge_all(_spec_arms("paper")) if r["key"] == "C1c"]
    assert row["quote"].startswith("there was an adequate solution") and row["rule"] and row["measures"]
    assert row["arms"] == {"pitt1": "pitt1-corridor"} and row["credit"] is None
