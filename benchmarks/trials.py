"""Trial throughput on one core: robot-steps per second through run_trials.

Usage: python benchmarks/trials.py [--repeats N]
Workload (issue 2): warehouse, 'open' start, 40 random rule sets of 50 rules,
full 2000-step trials where they survive.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from shared.maze import Maze
from shared.rules import random_rule_set
from shared.sim import run_trial, run_trials


def timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def measure(rule_sets: np.ndarray, maze: Maze, start: str, repeats: int) -> dict:
    seeds = np.arange(len(rule_sets))
    results = run_trials(rule_sets, maze, start=start, seeds=seeds)  # also warms the kernel
    steps = sum(r.steps for r in results)
    batched = min(
        timed(lambda: run_trials(rule_sets, maze, start=start, seeds=seeds)) for _ in range(repeats)
    )
    single = min(
        timed(lambda: [run_trial(r, maze, start=start, seed=int(s)) for r, s in zip(rule_sets, seeds)])
        for _ in range(repeats)
    )
    return {"steps": steps, "batched_s": batched, "single_s": single}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    maze = Maze.builtin("warehouse")
    random_sets = random_rule_set(np.random.default_rng(1), 50, size=(40,))
    t = time.perf_counter()
    run_trial(random_sets[0], maze)
    print(f"first call (kernel compile or cache load): {time.perf_counter() - t:.2f} s")
    m = measure(random_sets, maze, "open", args.repeats)
    print(f"40 random rule sets of 50 rules: {m['steps']} robot-steps in all")
    print(f"batched run_trials:  {m['steps'] / m['batched_s']:>12,.0f} robot-steps/s")
    print(f"one-by-one run_trial:{m['steps'] / m['single_s']:>12,.0f} robot-steps/s")
    print(f"one Pitt1 generation (40 trials, batched): {m['batched_s'] * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
