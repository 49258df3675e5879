"""The GA engines' cost: a 20-generation Pitt1 run on corridor, in-process.

Usage: python benchmarks/engine.py [--generations N] [--algorithm pitt1|mich1]
Prints total wall time and the share spent in the engine (ask + tell) versus
the trials (run_trials); the engine should be well under 1 % of a generation.
Both compiled kernels are loaded first (a one-off of ~0.1 s per process).
"""

from __future__ import annotations

import argparse
import time

from coordinator.config import from_dict
from coordinator.evaluate import InProcessEvaluator
from coordinator.evolve import trial_spec
from coordinator.operators import trial_seeds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=20)
    parser.add_argument("--algorithm", default="pitt1", choices=("pitt1", "mich1"))
    args = parser.parse_args()
    config = from_dict({"run": {"algorithm": args.algorithm, "maze": "corridor", "seed": 1}})
    evaluator = InProcessEvaluator(trial_spec(config))
    engine = config.make_engine()
    warm = config.make_engine()  # load both compiled kernels (trials, breeding) before timing
    warm.tell(evaluator.evaluate(warm.ask(), trial_seeds(1, 0, len(warm.ask()))))
    engine_s = trials_s = 0.0
    start = time.perf_counter()
    for generation in range(args.generations):
        t0 = time.perf_counter()
        candidates = engine.ask()
        t1 = time.perf_counter()
        results = evaluator.evaluate(candidates, trial_seeds(1, generation, len(candidates)))
        t2 = time.perf_counter()
        engine.tell(results)
        t3 = time.perf_counter()
        engine_s += (t1 - t0) + (t3 - t2)
        trials_s += t2 - t1
    total = time.perf_counter() - start
    print(f"{args.algorithm}, corridor, {args.generations} generations in-process: {total:.3f} s wall")
    print(f"engine (ask + tell): {engine_s * 1e3:.2f} ms = {100 * engine_s / total:.2f} % of the run")
    print(f"trials (run_trials): {trials_s * 1e3:.1f} ms = {100 * trials_s / total:.1f} %")
    print(
        f"per generation: engine {engine_s / args.generations * 1e3:.3f} ms, trials "
        f"{trials_s / args.generations * 1e3:.2f} ms"
    )


if __name__ == "__main__":
    main()
