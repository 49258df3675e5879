"""report.md: the report.json document as tables a person reads, in one number format
(:mod:`coordinator.results.numbers`)."""

from __future__ import annotations

from coordinator.results.numbers import count, metres, pvalue, share, spread


def _p(test: dict | None) -> str:
    return "—" if test is None else pvalue(test["p"])


def _cell(text: str) -> str:
    """Text for a markdown table cell: a | would end the cell."""
    return text.replace("|", "\\|")


def _algorithm(a: dict) -> str:
    return a["algorithm"] if a["credit"] is None else f"{a['algorithm']}, credit {a['credit']}"


def arms_table(arms: dict) -> list[str]:
    lines = [
        "| arm | algorithm | maze/start | generation limit | trials a generation | trial budget | runs | "
        "adequate (95 % CI) | generations to adequate | trials to adequate | final best D (m) | "
        "best-ever D (m) | best-ever survival (s) | active rules (distinct) | large-turn rules (distinct) "
        "| lost adequate |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, a in arms.items():
        settings = (
            f"| {name} | {_algorithm(a)} | {a['maze']}/{a['start']} | {a['generation_limit']} | "
            f"{a['trials_per_generation']} | {a['trial_budget']} |"
        )
        if a["state"] == "failed" and not a["runs"]:
            lines.append(f"{settings} failed: {_cell(a['error'])} |" + " |" * 9)
            continue
        runs = f"{a['runs']}/{a['runs_planned']}" + (f" (failed: {_cell(a['error'])})" if a["error"] else "")
        lines.append(
            f"{settings} {runs} | {share(a['adequate_runs'], a['runs'])} | "
            f"{spread(a['median_generations_to_adequate'], a['generations_to_adequate_iqr'])} | "
            f"{spread(a['median_trials_to_adequate'], a['trials_to_adequate_iqr'])} | "
            f"{spread(a['median_best_distance'], a['best_distance_iqr'], metres)} | "
            f"{spread(a['median_best_ever_distance'], a['best_ever_distance_iqr'], metres)} | "
            f"{count(a['median_best_ever_survival'])} ({a['best_ever_survived_runs']} full) | "
            f"{count(a['median_active_rules'])} ({count(a['median_distinct_active_rules'])}) | "
            f"{count(a['median_large_turn_rules'])} ({count(a['median_distinct_large_turn_rules'])}) | "
            f"{a['lost_adequate_runs']} |"
        )
    return lines


def comparisons_table(comparisons: list[dict], arms: dict) -> list[str]:
    lines = [
        "| a | b | adequate: Fisher p | generations to adequate: MWU p | trials to adequate: MWU p | "
        "final best D: MWU p |",
        "|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        lines.append(
            f"| {arms[c['a']]['label']} | {arms[c['b']]['label']} | {_p(c['adequate_fisher'])} | "
            f"{_p(c['generations_to_adequate_mwu'])} | {_p(c['trials_to_adequate_mwu'])} | "
            f"{_p(c['best_distance_mwu'])} |"
        )
    return lines


def claims_table(claims: list[dict]) -> list[str]:
    lines = [
        "| claim | § | the paper's words | measures | Mich1 credit | measured | rule | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in claims:
        cells = [
            c["key"], c["section"], f"“{c['quote']}”", c["measures"], c["credit"] or "—", c["measured"],
            c["rule"], f"**{c['verdict']}**",
        ]  # fmt: skip
        lines.append("| " + " | ".join(map(_cell, cells)) + " |")
    return lines


def verdict_summary(claims: list[dict]) -> str:
    """One line: how many claims got each verdict, the Pitt1-only claims apart from each Mich1 credit's."""
    by_credit: dict[str, dict[str, int]] = {}
    for c in claims:
        counts = by_credit.setdefault(
            "Pitt1 only" if c["credit"] is None else f"Mich1 credit {c['credit']}", {}
        )
        counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    return (
        "; ".join(
            f"{who}: " + ", ".join(f"{n} {v}" for v, n in counts.items()) for who, counts in by_credit.items()
        )
        + "."
    )


def markdown(doc: dict, figures: list[str]) -> str:
    seeds = doc["seeds"]
    out = [
        f"# Experiment {doc['experiment']}",
        "",
        f"{len(doc['arms'])} arms × {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}"
        + ("" if seeds == list(range(seeds[0], seeds[-1] + 1)) else ", not contiguous")
        + "). Rebuild with `animat report DIR`.",
        "",
    ]
    if doc["warnings"]:
        out += ["**Too few runs.**", "", *[f"- {w}" for w in doc["warnings"]], ""]
    out += [
        "## Arms",
        "",
        *arms_table(doc["arms"]),
        "",
        "Trial budget: generation limit × trials a generation, the most a run can spend. Adequate: the run "
        "held an adequate trial in some generation; the interval is Clopper–Pearson's exact 95 % CI. "
        "Medians with the interquartile range in brackets. Generations to adequate count up to and "
        "including the first adequate one; a run that never got there counts as infinite, so a median or "
        "quartile is never when more than that share never did. Final best D: the last generation's best. "
        "Best-ever: the run's best rule set (best.json), its survival (s; full = the whole trial), its "
        "active rules (fired above the cut-off) and the active ones with |θ| ≥ π/2, distinct rules in "
        "brackets. Lost adequate: reached adequate, and the last generation held none.",
        "",
    ]
    if doc["comparisons"]:
        out += [
            "## Comparisons",
            "",
            *comparisons_table(doc["comparisons"], doc["arms"]),
            "",
            "Two-sided tests: Fisher's exact on adequate / not adequate counts; Mann–Whitney U on "
            "generations and trials to adequate (never = ∞, ranked last) and on final best D.",
            "",
        ]
    if doc.get("claims"):
        out += [
            "## The paper's claims",
            "",
            verdict_summary(doc["claims"]),
            "",
            *claims_table(doc["claims"]),
            "",
            f"Directional claims are tested one-sided at α = {doc['alpha']:g}; P(a > b) is the "
            "common-language effect size (ties count half). *Untestable here*: both arms on a floor (no "
            "adequate run and every final best D below the fit level) or ceiling, or too few runs for any "
            "test to reach significance. *Untested*: an arm the claim needs is missing.",
            "",
        ]
    if figures:
        out += ["## Figures", ""]
        out += [f"![{name}]({name})" for name in figures]
        out.append("")
    return "\n".join(out)
