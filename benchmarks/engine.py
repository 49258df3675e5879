"""The GA engines' cost: a 20-generation Pitt1 run on corridor, in-process.

Usage: python benchmarks/engine.py [--generations N] [--repeats K] [--algorithm pitt1|mich1]
Prints, over K repeats of the same run, the wall time and the share spent in the
engine (ask + tell) versus the trials (run_trials), as the median and range;
the engine should be under 1 % of a generation. Both compiled kernels are
loaded first (a one-off of ~0.1 s per process).
"""

from __future__ import annotations

import argparse
import statistics
import time

from coordinator.engines.operators import trial_seeds
from coordinator.evaluation.evaluate import InProcessEvaluator
from coordinator.runs.config import from_dict
from coordinator.runs.evolve import trial_spec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--algorithm", default="pitt1", choices=("pitt1", "mich1"))
    args = parser.parse_args()
    config = from_dict({"run": {"algorithm": args.algorithm, "maze": "corridor", "seed": 1}})
    evaluator = InProcessEvaluator(trial_spec(config))
    warm = config.make_engine()  # load both compiled kernels (trials, breeding) before timing
    warm.tell(evaluator.evaluate(warm.ask(), trial_seeds(1, 0, len(warm.ask()))))
    runs = [timed_run(config, evaluator, args.generations) for _ in range(args.repeats)]
    shares = sorted(100 * e / total for e, _, total in runs)
    engine_ms = sorted(1e3 * e / args.generations for e, _, _ in runs)
    trials_ms = sorted(1e3 * t / args.generations for _, t, _ in runs)
    print(
        f"{args.algorithm}, corridor, {args.generations} generations in-process, {args.repeats} repeats: "
        f"median {statistics.median(t for _, _, t in runs):.3f} s wall"
    )
    print(
        f"engine share of the run: median {statistics.median(shares):.2f} % "
        f"(range {shares[0]:.2f}-{shares[-1]:.2f})"
    )
    print(
        f"per generation: engine median {statistics.median(engine_ms):.3f} ms, "
        f"trials median {statistics.median(trials_ms):.2f} ms"
    )


def timed_run(config, evaluator: InProcessEvaluator, generations: int) -> tuple[float, float, float]:
    """One run from the config's seed: (engine s, trials s, total s)."""
    engine = config.make_engine()
    engine_s = trials_s = 0.0
    start = time.perf_counter()
    for generation in range(generations):
        t0 = time.perf_counter()
        candidates = engine.ask()
        t1 = time.perf_counter()
        results = evaluator.evaluate(candidates, trial_seeds(1, generation, len(candidates)))
        t2 = time.perf_counter()
        engine.tell(results)
        t3 = time.perf_counter()
        engine_s += (t1 - t0) + (t3 - t2)
        trials_s += t2 - t1
    return engine_s, trials_s, time.perf_counter() - start


if __name__ == "__main__":
    main()
