"""An experiment's report: per-arm statistics over its runs, pairwise tests, report.json and report.md.

Everything here is read from the run directories (and ``experiment.json`` for
which runs ended and how), never from timings, so the same spec and seeds give
the same report.json whether the trials ran in-process or on any workers.

Definitions (docs/experiments.md):

- a run *reached adequate* if some generation held an adequate trial;
  *generations to adequate* counts generations up to and including the first
  such (adequate at generation 0 = 1), *trials to adequate* the trials spent
  by then. A run that never got there counts as infinitely long: medians and
  quartiles of these are ``null`` when more than that share of runs never got there;
- *best distance* is the final generation's best D (m); *best-ever* the best
  rule set of the whole run (best.json), with its survival (s) and rules:
  *active* rules fired (summed strength above the cut-off) in its trial,
  *large-turn* rules are active rules whose output MF centre has |θ| ≥ π/2;
- a run *lost adequate* if it reached adequate and its final generation held none;
- the 95 % CI of a fraction is Clopper–Pearson's (exact); arms are compared with
  Fisher's exact test on the adequate counts and two-sided Mann–Whitney U tests
  on generations and trials to adequate (never = ∞, ranked last) and best distance.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from coordinator.runs import config as run_config
from coordinator.runs.config import RunConfig
from coordinator.runs.experiment import Experiment
from coordinator.runs.rundir import RunDirectory, atomic_write

LARGE_TURN = math.pi / 2
"""rad: an output |θ| at least this is a large turn (the paper's "large turning angles")."""


@dataclass
class RunSummary:
    """What the report needs of one finished run."""

    run: str
    seed: int
    records: list[dict]
    generations_to_adequate: float  # inf: never
    trials_to_adequate: float
    best_distance: float
    best_ever_distance: float
    best_ever_survival: float  # s
    best_ever_survived: bool
    active_rules: int
    large_turn_rules: int
    lost_adequate: bool

    def to_dict(self) -> dict:
        return {
            "seed": self.seed,
            "generations": len(self.records),
            "generations_to_adequate": _finite(self.generations_to_adequate),
            "trials_to_adequate": _finite(self.trials_to_adequate),
            "best_distance": self.best_distance,
            "best_ever_distance": self.best_ever_distance,
            "best_ever_survival": self.best_ever_survival,
            "active_rules": self.active_rules,
            "large_turn_rules": self.large_turn_rules,
            "lost_adequate": self.lost_adequate,
        }


def _finite(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else x


def summarize_run(run_dir: RunDirectory, config: RunConfig, seed: int) -> RunSummary:
    records = run_dir.records()
    if not records:
        raise ValueError(f"{run_dir.path}: no generations recorded")
    first = next((r for r in records if r["adequate"]), None)
    best = json.loads((run_dir.path / "best.json").read_text())
    trial = best["trial"]
    rules = np.asarray(best["rules"], dtype=int)
    active = np.asarray(trial["activity"]) > 0
    theta = np.asarray(config.fuzzy.output_centres)[rules[:, 5] - 1]
    max_steps = config.trial.max_steps
    return RunSummary(
        run=run_dir.path.name,
        seed=seed,
        records=records,
        generations_to_adequate=math.inf if first is None else first["generation"] + 1,
        trials_to_adequate=math.inf if first is None else first["evaluations"],
        best_distance=records[-1]["best_distance"],
        best_ever_distance=trial["distance"],
        best_ever_survival=trial["steps"] * config.robot.dt,
        best_ever_survived=not trial["collided"] and trial["steps"] >= max_steps,
        active_rules=int(active.sum()),
        large_turn_rules=int((active & (np.abs(theta) >= LARGE_TURN - 1e-9)).sum()),
        lost_adequate=first is not None and not records[-1]["adequate"],
    )


def quantiles(values: list[float], qs=(0.25, 0.5, 0.75)) -> list[float | None]:
    """Quantiles (linear interpolation) of values that may hold +inf (never); None where inf."""
    if not values:
        return [None for _ in qs]
    v = np.sort(np.asarray(values, dtype=float))
    out = []
    for q in qs:
        pos = q * (len(v) - 1)
        lo, hi = v[math.floor(pos)], v[math.ceil(pos)]
        x = lo if lo == hi else lo + (hi - lo) * (pos - math.floor(pos))
        out.append(_finite(float(x)))
    return out


def proportion_ci(k: int, n: int) -> list[float] | None:
    """Clopper–Pearson (exact) 95 % interval of k successes in n."""
    if n == 0:
        return None
    ci = stats.binomtest(k, n).proportion_ci(0.95, method="exact")
    return [float(ci.low), float(ci.high)]


def _stat(values: list[float]) -> dict:
    q1, med, q3 = quantiles(values)
    return {"median": med, "iqr": [q1, q3]}


def arm_statistics(about: dict, runs: list[RunSummary]) -> dict:
    """The per-arm block of report.json (``about``: the arm's settings and failure, if any)."""
    n = len(runs)
    k = sum(math.isfinite(r.generations_to_adequate) for r in runs)
    gens = _stat([r.generations_to_adequate for r in runs])
    trials = _stat([r.trials_to_adequate for r in runs])
    best = _stat([r.best_distance for r in runs])
    ever = _stat([r.best_ever_distance for r in runs])
    survival = _stat([r.best_ever_survival for r in runs])
    active = _stat([r.active_rules for r in runs])
    large = _stat([r.large_turn_rules for r in runs])
    return {
        **about,
        "runs": n,
        "adequate_runs": k,
        "adequate_fraction": k / n if n else None,
        "adequate_fraction_ci95": proportion_ci(k, n),
        "median_generations_to_adequate": gens["median"],
        "generations_to_adequate_iqr": gens["iqr"],
        "median_trials_to_adequate": trials["median"],
        "trials_to_adequate_iqr": trials["iqr"],
        "median_best_distance": best["median"],
        "best_distance_iqr": best["iqr"],
        "median_best_ever_distance": ever["median"],
        "best_ever_distance_iqr": ever["iqr"],
        "median_best_ever_survival": survival["median"],
        "best_ever_survived_runs": sum(r.best_ever_survived for r in runs),
        "median_active_rules": active["median"],
        "active_rules_iqr": active["iqr"],
        "median_large_turn_rules": large["median"],
        "large_turn_rules_iqr": large["iqr"],
        "lost_adequate_runs": sum(r.lost_adequate for r in runs),
        "per_run": {r.run: r.to_dict() for r in runs},
    }


def _mwu(a: list[float], b: list[float]) -> dict | None:
    if not a or not b:
        return None
    if len(set(a) | set(b)) == 1:  # all tied (e.g. none adequate on either side): no evidence
        return {"u": len(a) * len(b) / 2, "p": 1.0}
    res = stats.mannwhitneyu(a, b, alternative="two-sided")
    return {"u": float(res.statistic), "p": float(res.pvalue)}


def compare(name_a: str, a: list[RunSummary], name_b: str, b: list[RunSummary]) -> dict:
    """Two-sided tests of arm a against arm b (see the module docstring)."""
    ka = sum(math.isfinite(r.generations_to_adequate) for r in a)
    kb = sum(math.isfinite(r.generations_to_adequate) for r in b)
    fisher = None
    if a and b:
        odds, p = stats.fisher_exact([[ka, len(a) - ka], [kb, len(b) - kb]])
        fisher = {"odds_ratio": _finite(float(odds)), "p": float(p)}
    return {
        "a": name_a,
        "b": name_b,
        "adequate_fisher": fisher,
        "generations_to_adequate_mwu": _mwu(
            [r.generations_to_adequate for r in a], [r.generations_to_adequate for r in b]
        ),
        "trials_to_adequate_mwu": _mwu([r.trials_to_adequate for r in a], [r.trials_to_adequate for r in b]),
        "best_distance_mwu": _mwu([r.best_distance for r in a], [r.best_distance for r in b]),
    }


@dataclass
class ArmRuns:
    """An arm's settings, its finished runs and, if its runs failed, the first error."""

    name: str
    config: RunConfig
    runs: list[RunSummary]
    planned: int
    error: str | None
    runs_dir: Path

    def about(self) -> dict:
        c = self.config
        return {
            "algorithm": c.run.algorithm,
            "maze": c.maze.name,
            "start": c.run.start or c.maze.default_start,
            "generation_limit": c.run.generations,
            "trials_per_generation": getattr(c.engine, "population", 1),
            "rules": c.engine.rules,
            "state": "failed" if self.error else "ok",
            "error": self.error,
            "runs_planned": self.planned,
        }


def collect(exp: Experiment) -> dict[str, ArmRuns]:
    """Every arm's finished runs, read from the run directories."""
    arms = {}
    for name, arm in exp.arms.items():
        config = run_config.from_dict(arm.config_doc)
        runs, error = [], None
        for seed in exp.seeds:
            run = f"{name}-seed{seed}"
            how = exp.ended.get(run, {})
            if how.get("state") == "failed":
                error = error or how["error"]
            elif how.get("state") == "finished":
                runs.append(
                    summarize_run(
                        exp.run_dir(run), run_config.from_dict(arm.config_doc, {"seed": seed}), seed
                    )
                )
        arms[name] = ArmRuns(name, config, runs, len(exp.seeds), error, exp.path / "runs")
    return arms


def build(exp: Experiment, arms: dict[str, ArmRuns]) -> dict:
    """report.json's document, from the experiment and its :func:`collect`-ed arms."""
    from coordinator.results.report_claims import claims_for

    doc = {
        "experiment": exp.name,
        "seeds": list(exp.seeds),
        "arms": {name: arm_statistics(a.about(), a.runs) for name, a in arms.items()},
        "comparisons": [compare(a, arms[a].runs, b, arms[b].runs) for a, b in exp.compare],
    }
    claims = claims_for(exp.name, arms)
    if claims is not None:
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
