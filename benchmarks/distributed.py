"""Zenoh dispatch overhead on this machine: 2 local workers vs 2 multiprocessing processes.

Usage: python benchmarks/distributed.py [--generations N] [--repeats K]
Workload: the candidates of the first N generations of a Pitt1 run on
warehouse/open (a realistic mix of early crashes and long survivors).
Prints: the generation wall time over zenoh divided by the same generation in a
multiprocessing pool (no zenoh) for several batch sizes; and the round trip of a
one-candidate query (median, p99).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time

import numpy as np

from coordinator.engines.operators import trial_seeds
from coordinator.evaluation.dispatch import ZenohEvaluator
from coordinator.evaluation.evaluate import InProcessEvaluator, TrialSpec
from coordinator.evaluation.launch import free_loopback_port, start_local_workers, stop_processes
from coordinator.runs.config import from_dict
from coordinator.runs.evolve import trial_spec
from shared import zenoh_config
from shared.sim import run_trials

SPEC: TrialSpec | None = None


def _init(spec: TrialSpec) -> None:
    global SPEC
    SPEC = spec
    _evaluate((np.ones((1, 1, 6), dtype=np.int64), np.zeros(1, dtype=np.int64)))


def _evaluate(batch):
    rule_sets, seeds = batch
    s = SPEC
    return run_trials(rule_sets, s.maze, s.start, seeds, robot=s.robot, fuzzy=s.fuzzy, max_steps=s.max_steps)


def generations(n: int):
    config = from_dict({"run": {"maze": "warehouse", "start": "open", "seed": 3}})
    engine = config.make_engine()
    local = InProcessEvaluator(trial_spec(config))
    out = []
    for g in range(n):
        candidates = engine.ask()
        seeds = trial_seeds(3, g, len(candidates))
        out.append((candidates, seeds))
        engine.tell(local.evaluate(candidates, seeds))
    return trial_spec(config), out


def pool_generation(pool, candidates, seeds, batch):
    chunks = [(candidates[i : i + batch], seeds[i : i + batch]) for i in range(0, len(candidates), batch)]
    return [r for part in pool.imap(_evaluate, chunks) for r in part]


def timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    spec, gens = generations(args.generations)

    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    session = zenoh_config.open_session(zenoh_config.build_config("peer", listen=[endpoint]))
    workers = start_local_workers(2, endpoint, "bench")
    pool = mp.get_context("spawn").Pool(2, initializer=_init, initargs=(spec,))
    try:
        evaluator = ZenohEvaluator(session, spec, "bench", batch_size=None)
        while len(evaluator.workers) < 2:
            evaluator.pump(0.1)
        trials = sum(r.steps for c, s in gens for r in evaluator.evaluate(c, s))
        print(f"workload: {len(gens)} Pitt1 generations of 40 trials, {trials} robot-steps")
        print(f"{'batch':>5} {'zenoh ms/gen':>13} {'mp ms/gen':>10} {'ratio':>6}")
        for batch in (None, 1, 2, 5, 8, 10, 20):
            evaluator.batch_size = batch
            size = batch or 10  # the dispatcher's default: 40 candidates / (2 workers x 2 in flight)
            zen = mpt = float("inf")
            for _ in range(args.repeats):  # alternated, the best of each: the machine's noise hits both
                zen = min(zen, timed(lambda: [evaluator.evaluate(c, s) for c, s in gens]))
                mpt = min(mpt, timed(lambda size=size: [pool_generation(pool, c, s, size) for c, s in gens]))
            n = len(gens)
            print(f"{batch or 'dflt':>5} {zen / n * 1e3:>13.1f} {mpt / n * 1e3:>10.1f} {zen / mpt:>6.2f}")

        one = gens[0][0][:1], gens[0][1][:1]
        local = InProcessEvaluator(spec)
        trial_ms = min(timed(lambda: local.evaluate(*one)) for _ in range(20)) * 1e3
        lat = sorted(timed(lambda: evaluator.evaluate(*one)) * 1e3 for _ in range(500))
        print(
            f"one-candidate query round trip: median {statistics.median(lat):.2f} ms, "
            f"p99 {lat[int(0.99 * len(lat))]:.2f} ms (the trial itself: {trial_ms:.2f} ms)"
        )
        evaluator.close()
    finally:
        pool.terminate()
        stop_processes(workers)
        session.close()


if __name__ == "__main__":
    main()
