"""An experiment's report: per-arm statistics over its runs, pairwise tests, the paper's claims,
report.json and report.md.

Everything here is read from the run directories (and ``experiment.json`` for
which runs ended and how), never from timings, so the same spec and seeds give
the same report.json whether the trials ran in-process or on any workers. The
run and arm figures are :mod:`coordinator.results.summary`'s, the tests
:mod:`coordinator.results.stats`'s, the claims :mod:`coordinator.results.claims`'s.
Arms are compared with Fisher's exact test on the adequate counts and two-sided
Mann–Whitney U tests on generations and trials to adequate (never = ∞, ranked
last) and final best D; a fraction carries its Clopper–Pearson 95 % CI.
"""

from __future__ import annotations

import json
from pathlib import Path

from coordinator.results import stats
from coordinator.results.claims import judge_all
from coordinator.results.summary import ArmFigures, ArmRuns, RunSummary, collect
from coordinator.runs.experiment import Experiment
from coordinator.runs.rundir import atomic_write


def _stat(values: list[float]) -> dict:
    q1, med, q3 = stats.quantiles(values)
    return {"median": med, "iqr": [q1, q3]}


def arm_statistics(arm: ArmRuns) -> dict:
    """The per-arm block of report.json: the arm's settings, how its runs went, and their statistics."""
    f, runs = arm.figures, arm.runs
    n = len(runs)
    k = sum(r.adequate for r in runs)
    ci = stats.proportion_ci(k, n)
    doc = {
        "label": f.label,
        "algorithm": f.algorithm,
        "credit": f.credit,
        "maze": f.maze,
        "start": f.start,
        **f.settings,
        "generation_limit": f.generation_limit,
        "trials_per_generation": f.trials_per_generation,
        "trial_budget": f.budget,
        "state": "failed" if arm.error else "ok",
        "error": arm.error,
        "runs_planned": arm.planned,
        "runs": n,
        "adequate_runs": k,
        "adequate_fraction": k / n if n else None,
        "adequate_fraction_ci95": None if ci is None else list(ci),
    }
    for key, value in (
        ("generations_to_adequate", lambda r: r.generations_to_adequate),
        ("trials_to_adequate", lambda r: r.trials_to_adequate),
        ("best_distance", lambda r: r.best_distance),
        ("best_ever_distance", lambda r: r.best_ever_distance),
        ("best_ever_survival", lambda r: r.best_ever_survival),
        ("active_rules", lambda r: r.active_rules),
        ("distinct_active_rules", lambda r: r.distinct_active_rules),
        ("large_turn_rules", lambda r: r.large_turn_rules),
        ("distinct_large_turn_rules", lambda r: r.distinct_large_turn_rules),
    ):
        s = _stat([value(r) for r in runs])
        doc[f"median_{key}"], doc[f"{key}_iqr"] = s["median"], s["iqr"]
    doc["best_ever_survived_runs"] = sum(r.best_ever_survived for r in runs)
    doc["lost_adequate_runs"] = sum(r.lost_adequate for r in runs)
    doc["per_run"] = {r.run: r.to_dict() for r in runs}
    return doc


def _test(test: stats.Test | None) -> dict | None:
    return None if test is None else {"p": test.p, "effect": test.effect}


def compare(name_a: str, a: tuple[RunSummary, ...], name_b: str, b: tuple[RunSummary, ...]) -> dict:
    """Two-sided tests of arm a against arm b (see the module docstring)."""
    ka, kb = sum(r.adequate for r in a), sum(r.adequate for r in b)
    return {
        "a": name_a,
        "b": name_b,
        "adequate_fisher": _test(stats.fisher(ka, len(a), kb, len(b))),
        **{
            f"{key}_mwu": _test(
                stats.mann_whitney([getattr(r, key) for r in a], [getattr(r, key) for r in b])
            )
            for key in ("generations_to_adequate", "trials_to_adequate", "best_distance")
        },
    }


def small_sample_warnings(arms: dict[str, ArmFigures], pairs: tuple[tuple[str, str], ...]) -> list[str]:
    """A line for each compared pair whose run counts let no test reach p < ALPHA."""
    out = []
    for a, b in pairs:
        na, nb = len(arms[a].runs), len(arms[b].runs)
        if not na or not nb:
            continue
        mwu = stats.smallest_mwu_p(na, nb)
        fisher = stats.fisher(na, na, 0, nb).p
        if min(mwu, fisher) >= stats.ALPHA:
            out.append(
                f"{a} against {b}: with {na} and {nb} runs no test can reach p < {stats.ALPHA:g} "
                f"(the smallest two-sided p: Mann–Whitney {mwu:.2g}, Fisher {fisher:.2g}); "
                "run more seeds"
            )
    return out


def build(exp: Experiment, arms: dict[str, ArmRuns]) -> dict:
    """report.json's document, from the experiment and its :func:`collect`-ed arms."""
    figures = {name: a.figures for name, a in arms.items()}
    doc = {
        "experiment": exp.name,
        "seeds": list(exp.seeds),
        "alpha": stats.ALPHA,
        "arms": {name: arm_statistics(a) for name, a in arms.items()},
        "comparisons": [compare(a, arms[a].runs, b, arms[b].runs) for a, b in exp.compare],
        "warnings": small_sample_warnings(figures, exp.compare),
    }
    claims = judge_all(figures)
    if claims:
        doc["claims"] = claims
    return doc


def write_report(path: str | Path, figures: bool = True) -> list[Path]:
    """Rebuild report.json, report.md (and the figures) in experiment directory ``path``."""
    from coordinator.results.report_text import markdown

    exp = Experiment.open(path, lock=False)
    arms = collect(exp)
    doc = build(exp, arms)
    written = [exp.path / "report.json", exp.path / "report.md"]
    atomic_write(written[0], (json.dumps(doc, indent=1) + "\n").encode())
    names = []
    if figures:
        from coordinator.results.report_figures import save_figures

        names = save_figures(exp.path, arms)
        written += [exp.path / n for n in names]
    atomic_write(written[1], markdown(doc, names).encode())
    return written
