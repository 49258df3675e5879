"""What an experiment's report reads of its runs: one :class:`RunSummary` a run, one
:class:`ArmFigures` an arm. The claims' judges are pure functions of these.

Definitions (docs/experiments.md):

- a run *reached adequate* if some generation held an adequate trial;
  *generations to adequate* counts generations up to and including the first
  such (adequate at generation 0 = 1), *trials to adequate* the trials spent
  by then; a run that never got there counts as infinitely long;
- *generation best* is each generation's best D (m); the *final* best D the last one's;
- *best-ever* is the best rule set of the whole run (best.json): its D, its
  survival (s) and its rules: *active* rules fired (summed strength above the
  cut-off) in its trial, *large-turn* rules are active rules whose output MF
  centre has |θ| ≥ π/2; *distinct* counts identical rules once;
- a run *lost adequate* if it reached adequate and its final generation held none.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coordinator.engines.registry import ENGINES
from coordinator.results.stats import finite
from coordinator.runs import config as run_config
from coordinator.runs.config import RunConfig
from coordinator.runs.experiment import Experiment
from coordinator.runs.rundir import RunDirectory
from shared.sim import is_adequate, run_trial

LARGE_TURN = math.pi / 2
"""rad: an output |θ| at least this is a large turn (the paper's "large turning angles")."""
CLOSED = "closed"
"""The warehouse's closed-in start, from which §5 says no open-start rule set copes."""
SURVIVAL_GENERATION = 8
"""Figure 6: the best rule set of Pitt1's generation 8 (0-based, as the run records count) on
warehouse/closed lasts the whole trial."""


@dataclass(frozen=True)
class RunSummary:
    """What the report needs of one finished run."""

    run: str
    seed: int
    generation_best: tuple[float, ...]  # each generation's best D (m)
    generations_to_adequate: float = math.inf
    """A count, not a generation number: generations run up to and including the first adequate one
    (adequate at generation 0 = 1); inf: never."""
    trials_to_adequate: float = math.inf
    best_ever_distance: float = 0.0
    best_ever_survival: float = 0.0  # s
    best_ever_survived: bool = False
    active_rules: int = 0
    distinct_active_rules: int = 0
    large_turn_rules: int = 0
    distinct_large_turn_rules: int = 0
    lost_adequate: bool = False
    closed_start_adequate: bool | None = None  # best-ever replayed from the closed start (None: not run)
    survived_at_generation: bool | None = None  # SURVIVAL_GENERATION's best lasted the trial (None: none)

    @property
    def best_distance(self) -> float:
        """The final generation's best D (m)."""
        return self.generation_best[-1]

    @property
    def adequate(self) -> bool:
        return math.isfinite(self.generations_to_adequate)

    def to_dict(self) -> dict:
        return {
            "seed": self.seed,
            "generations": len(self.generation_best),
            "generations_to_adequate": finite(self.generations_to_adequate),
            "trials_to_adequate": finite(self.trials_to_adequate),
            "best_distance": self.best_distance,
            "best_ever_distance": self.best_ever_distance,
            "best_ever_survival": self.best_ever_survival,
            "active_rules": self.active_rules,
            "distinct_active_rules": self.distinct_active_rules,
            "large_turn_rules": self.large_turn_rules,
            "distinct_large_turn_rules": self.distinct_large_turn_rules,
            "lost_adequate": self.lost_adequate,
            "closed_start_adequate": self.closed_start_adequate,
            "survived_at_generation_8": self.survived_at_generation,
        }


@dataclass(frozen=True)
class ArmFigures:
    """An arm's settings as the claims read them, and its finished runs."""

    name: str
    algorithm: str
    maze: str
    start: str
    generation_limit: int
    trials_per_generation: int
    fit_distance: float  # m: the D of an adequate trial (adequate_fraction × the maze's diagonal)
    diagonal: float  # m: the maze's
    credit: str | None = None  # Mich1's credit assignment
    settings: dict = field(default_factory=dict)  # engine parameters: population, rules, parents
    runs: tuple[RunSummary, ...] = ()

    @property
    def budget(self) -> int:
        """The most trials a run can take."""
        return self.generation_limit * self.trials_per_generation

    @property
    def label(self) -> str:
        """The arm's name, with its Mich1 credit."""
        return self.name if self.credit is None else f"{self.name} (credit {self.credit})"


def _distinct(rules: np.ndarray) -> int:
    return len({tuple(r) for r in rules.tolist()})


def summarize_run(run_dir: RunDirectory, config: RunConfig, seed: int) -> RunSummary:
    """A finished run's figures, read from its directory (and, for a warehouse/open run, its best-ever
    rule set replayed from the closed start)."""
    records = run_dir.records()
    if not records:
        raise ValueError(f"{run_dir.path}: no generations recorded")
    first = next((r for r in records if r["adequate"]), None)
    best = json.loads((run_dir.path / "best.json").read_text())
    trial = best["trial"]
    rules = np.asarray(best["rules"], dtype=int)
    active = np.asarray(trial["activity"]) > 0
    theta = np.asarray(config.fuzzy.output_centres)[rules[:, 5] - 1]
    large = active & (np.abs(theta) >= LARGE_TURN - 1e-9)
    max_steps = config.trial.max_steps
    return RunSummary(
        run=run_dir.path.name,
        seed=seed,
        generation_best=tuple(r["best_distance"] for r in records),
        generations_to_adequate=math.inf if first is None else first["generation"] + 1,
        trials_to_adequate=math.inf if first is None else first["evaluations"],
        best_ever_distance=trial["distance"],
        best_ever_survival=trial["steps"] * config.robot.dt,
        best_ever_survived=not trial["collided"] and trial["steps"] >= max_steps,
        active_rules=int(active.sum()),
        distinct_active_rules=_distinct(rules[active]),
        large_turn_rules=int(large.sum()),
        distinct_large_turn_rules=_distinct(rules[large]),
        lost_adequate=first is not None and not records[-1]["adequate"],
        closed_start_adequate=_closed_start_adequate(config, rules, trial["seed"]),
        survived_at_generation=_survived(run_dir, SURVIVAL_GENERATION, max_steps),
    )


def _closed_start_adequate(config: RunConfig, rules: np.ndarray, seed: int) -> bool | None:
    """Whether ``rules`` is adequate from the maze's closed start; None if the run started there or the
    maze has none."""
    start = config.run.start or config.maze.default_start
    if CLOSED not in config.maze.starts or start == CLOSED:
        return None
    c = config
    result = run_trial(
        rules, c.maze, start=CLOSED, seed=seed, robot=c.robot, fuzzy=c.fuzzy, max_steps=c.trial.max_steps
    )
    return bool(is_adequate(result, c.maze, c.trial.max_steps, c.trial.adequate_fraction))


def _survived(run_dir: RunDirectory, generation: int, max_steps: int) -> bool | None:
    path = run_dir.path / "generations" / f"{generation:04d}.json"
    if not path.exists():
        return None
    trial = json.loads(path.read_text())["trial"]
    return not trial["collided"] and trial["steps"] >= max_steps


def arm_figures(name: str, config: RunConfig, runs: list[RunSummary]) -> ArmFigures:
    """An arm's :class:`ArmFigures` from its resolved config and its runs."""
    engine = config.engine
    keys = ENGINES[config.run.algorithm].settings
    return ArmFigures(
        name=name,
        algorithm=config.run.algorithm,
        maze=config.maze.name,
        start=config.run.start or config.maze.default_start,
        generation_limit=config.run.generations,
        trials_per_generation=engine.trials_per_generation,
        fit_distance=config.trial.adequate_fraction * config.maze.diagonal,
        diagonal=config.maze.diagonal,
        credit=getattr(engine, "credit", None),
        settings={k: getattr(engine, k) for k in keys},
        runs=tuple(runs),
    )


@dataclass
class ArmRuns:
    """An arm's figures and how its runs went: planned, and the first failure, if any."""

    figures: ArmFigures
    config: RunConfig
    planned: int
    error: str | None
    runs_dir: Path

    @property
    def name(self) -> str:
        return self.figures.name

    @property
    def runs(self) -> tuple[RunSummary, ...]:
        return self.figures.runs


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
                seeded = run_config.from_dict(arm.config_doc, {"seed": seed})
                runs.append(summarize_run(exp.run_dir(run), seeded, seed))
        arms[name] = ArmRuns(
            arm_figures(name, config, runs), config, len(exp.seeds), error, exp.path / "runs"
        )
    return arms
