"""report.md: the report.json document as tables a person reads."""

from __future__ import annotations


def _num(x, digits: int = 2) -> str:
    if x is None:
        return "—"
    if isinstance(x, int) or float(x).is_integer():
        return f"{x:g}" if abs(x) < 1e6 else f"{x:.0f}"
    return f"{x:.{digits}f}"


def _iqr(pair) -> str:
    return "—" if pair is None or pair == [None, None] else f"{_num(pair[0])}–{_num(pair[1])}"


def _p(test: dict | None) -> str:
    if test is None:
        return "—"
    p = test["p"]
    return f"{p:.2g}" if p >= 0.001 else f"{p:.1e}"


def arms_table(arms: dict) -> list[str]:
    lines = [
        "| arm | runs | adequate (95 % CI) | generations to adequate, median (IQR) | "
        "trials to adequate, median (IQR) | final best D m, median (IQR) | best-ever D m | "
        "best-ever survival s | active rules | large-turn rules | lost adequate |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, a in arms.items():
        if a["state"] == "failed" and not a["runs"]:
            lines.append(f"| {name} | failed: {_cell(a['error'])} |" + " |" * 9)
            continue
        ci = a["adequate_fraction_ci95"]
        frac = f"{a['adequate_runs']}/{a['runs']} ({ci[0]:.2f}–{ci[1]:.2f})" if ci is not None else "—"
        runs = f"{a['runs']}/{a['runs_planned']}" + (f" (failed: {_cell(a['error'])})" if a["error"] else "")
        lines.append(
            f"| {name} | {runs} | {frac} | {_num(a['median_generations_to_adequate'])} "
            f"({_iqr(a['generations_to_adequate_iqr'])}) | {_num(a['median_trials_to_adequate'])} "
            f"({_iqr(a['trials_to_adequate_iqr'])}) | {_num(a['median_best_distance'])} "
            f"({_iqr(a['best_distance_iqr'])}) | {_num(a['median_best_ever_distance'])} | "
            f"{_num(a['median_best_ever_survival'], 1)} ({a['best_ever_survived_runs']} full) | "
            f"{_num(a['median_active_rules'])} | {_num(a['median_large_turn_rules'])} | "
            f"{a['lost_adequate_runs']} |"
        )
    return lines


def comparisons_table(comparisons: list[dict]) -> list[str]:
    lines = [
        "| a | b | adequate: Fisher p | generations to adequate: MWU p | trials to adequate: MWU p | "
        "final best D: MWU p |",
        "|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        lines.append(
            f"| {c['a']} | {c['b']} | {_p(c['adequate_fisher'])} | {_p(c['generations_to_adequate_mwu'])} | "
            f"{_p(c['trials_to_adequate_mwu'])} | {_p(c['best_distance_mwu'])} |"
        )
    return lines


def _cell(text: str) -> str:
    """Text for a markdown table cell: a | would end the cell."""
    return text.replace("|", "\\|")


def claims_table(claims: list[dict]) -> list[str]:
    lines = ["| § | claim (quoted) | measured | rule | verdict |", "|---|---|---|---|---|"]
    for c in claims:
        cells = [c["section"], f"“{c['quote']}”", c["measured"], c["rule"], f"**{c['verdict']}**"]
        lines.append("| " + " | ".join(map(_cell, cells)) + " |")
    return lines


def markdown(doc: dict, figures: list[str]) -> str:
    seeds = doc["seeds"]
    out = [
        f"# Experiment {doc['experiment']}",
        "",
        f"{len(doc['arms'])} arms × {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}"
        + ("" if seeds == list(range(seeds[0], seeds[-1] + 1)) else ", not contiguous")
        + "). Rebuild with `animat report DIR`.",
        "",
        "## Arms",
        "",
        *arms_table(doc["arms"]),
        "",
        "Adequate: the run held an adequate trial in some generation; the interval is Clopper–Pearson's "
        "exact 95 % CI. Generations to adequate count up to and including the first adequate one; "
        "a run that never got there counts as infinite, so a median is — when more than half never did. "
        "Final best D: the last generation's best. Best-ever: the run's best rule set (best.json), its "
        "survival (s; full = the whole trial), its active rules (fired above the cut-off) and the active "
        "ones with |θ| ≥ π/2. Lost adequate: reached adequate, and the last generation held none.",
        "",
    ]
    if doc["comparisons"]:
        out += [
            "## Comparisons",
            "",
            *comparisons_table(doc["comparisons"]),
            "",
            "Two-sided tests: Fisher's exact on adequate / not adequate counts; Mann–Whitney U on "
            "generations and trials to adequate (never = ∞, ranked last) and on final best D.",
            "",
        ]
    if "claims" in doc:
        out += ["## The paper's claims", "", *claims_table(doc["claims"]), ""]
    if figures:
        out += ["## Figures", ""]
        out += [f"![{name}]({name})" for name in figures]
        out.append("")
    return "\n".join(out)
