"""The generation loop: ask -> evaluate -> tell -> record, checkpointed after every generation.

A run started afresh and a run resumed from its checkpoint take the same path
through here, so a resumed run is identical, generation for generation, to one
that was never stopped (docs/model.md, Determinism): the engine's state carries its
random generator and trial seeds depend only on (run seed, generation, index).
"""

from __future__ import annotations

import statistics
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from coordinator.engines.operators import trial_seeds
from coordinator.engines.registry import ENGINES
from coordinator.evaluation.evaluate import Evaluator, TrialSpec
from coordinator.runs import config as run_config
from coordinator.runs.config import RunConfig
from coordinator.runs.rundir import RunDirectory
from shared.sim import TrialResult, best_index, is_adequate


@dataclass
class StopFlag:
    """Set by a signal handler; checked between generations (and by evaluators while waiting)."""

    signal: int | None = None

    @property
    def requested(self) -> bool:
        return self.signal is not None


@dataclass
class Outcome:
    """How a call to :func:`evolve` ended: ``reason`` is one of generations, adequate, target, stopped."""

    reason: str
    generation: int
    best_fitness: float


def trial_spec(config: RunConfig) -> TrialSpec:
    t = config.trial
    return TrialSpec(
        config.maze,
        config.run.start,
        config.robot,
        config.fuzzy,
        t.max_steps,
        t.blame_window,
        t.adequate_fraction,
        config.engine.needs_credit,
    )


def generation_record(
    generation: int,
    evaluations: int,
    results: list[TrialResult],
    adequate: bool,
    wall_time: float,
    elapsed: float,
    served_by: list[str],
    trials: int,
) -> dict:
    """One line of generations.jsonl. Fitness is D in m; times in s; ``evaluated_by``: how many of
    the generation's results each worker (or ``in-process``) gave; ``trials``: the trials the
    generation took, re-evaluations that checked the workers included."""
    fitness = [r.fitness for r in results]
    best = best_index(results)
    return {
        "generation": generation,
        "evaluations": evaluations,
        "evaluations_in_generation": len(results),
        "trials": trials,
        "best": max(fitness),
        "mean": statistics.fmean(fitness),
        "median": statistics.median(fitness),
        "worst": min(fitness),
        "best_distance": results[best].distance,
        "best_steps": results[best].steps,
        "collided": sum(r.collided for r in results),
        "adequate": adequate,
        "wall_time": wall_time,
        "elapsed": elapsed,
        "evaluated_by": dict(sorted(Counter(served_by).items())),
    }


def _fresh_totals() -> dict:
    return {"evaluations": 0, "best_fitness": -1.0, "elapsed": 0.0, "first_adequate": None}


def open_run(run_dir: RunDirectory, config: RunConfig | None, generations: int | None = None):
    """A fresh engine for a new run (``config`` given), or the engine and totals from the checkpoint.

    Returns (config, engine, totals) with totals {evaluations, best_fitness, elapsed, first_adequate}.
    """
    if config is not None:
        run_dir.create(config.to_dict())
        return config, config.make_engine(), _fresh_totals()
    config = run_config.from_dict(run_dir.config(), {"generations": generations})
    run_dir.lock()
    state = run_dir.read_checkpoint()
    if state is None:
        if any(r["generation"] > 0 for r in run_dir.records()):
            raise ValueError(
                f"{run_dir.checkpoint_path} is missing but {run_dir.generations_path} records later "
                "generations: cannot resume"
            )
        run_dir.keep_records_before(0)  # a crash between generation 0's record and its checkpoint
        return config, config.make_engine(), _fresh_totals()
    engine = ENGINES[config.run.algorithm].from_state(state["engine"])
    run_dir.keep_records_before(engine.generation)
    return config, engine, state["totals"]


def evolve(
    run_dir: RunDirectory,
    config: RunConfig,
    engine,
    totals: dict,
    evaluator: Evaluator,
    stop: StopFlag | None = None,
    on_generation: Callable[[dict], None] | None = None,
) -> Outcome:
    """Run generations until a stop condition; every finished generation is recorded and checkpointed."""
    stop = stop or StopFlag()
    settings = config.run
    while engine.generation < settings.generations:
        if stop.requested:
            return Outcome("stopped", engine.generation, totals["best_fitness"])
        generation = engine.generation
        candidates = engine.ask()
        seeds = trial_seeds(settings.seed, generation, len(candidates))
        started = time.perf_counter()
        results = evaluator.evaluate(candidates, seeds)
        engine.tell(results)
        wall_time = time.perf_counter() - started
        totals["evaluations"] += len(results)
        totals["elapsed"] += wall_time
        adequate = [
            is_adequate(r, config.maze, config.trial.max_steps, config.trial.adequate_fraction)
            for r in results
        ]
        record = generation_record(
            generation, totals["evaluations"], results, any(adequate), wall_time, totals["elapsed"],
            evaluator.served_by, evaluator.trials,
        )  # fmt: skip
        best = best_index(results)
        meta = {"generation": generation, "algorithm": settings.algorithm, "maze": config.maze.name}
        run_dir.save_rule_set(f"generations/{generation:04d}", candidates[best], results[best], **meta)
        if results[best].fitness > totals["best_fitness"]:
            totals["best_fitness"] = results[best].fitness
            run_dir.save_rule_set("best", candidates[best], results[best], **meta)
        if any(adequate) and totals["first_adequate"] is None:
            totals["first_adequate"] = generation
            first = best_index(results, adequate)
            run_dir.save_rule_set("adequate", candidates[first], results[first], **meta)
        run_dir.append_record(record)
        run_dir.write_checkpoint({"engine": engine.state(), "totals": totals})
        if on_generation:
            on_generation(record)
        if settings.until_adequate and any(adequate):
            return Outcome("adequate", engine.generation, totals["best_fitness"])
        if settings.target_fitness is not None and record["best"] >= settings.target_fitness:
            return Outcome("target", engine.generation, totals["best_fitness"])
    return Outcome("generations", engine.generation, totals["best_fitness"])
