"""Trial throughput on one core: robot-steps per second through run_trials.

Usage: python benchmarks/trials.py [--repeats N]
Workload (issue 2): warehouse, 'open' start, 40 random rule sets of 50 rules,
full 2000-step trials where they survive. Then long trials as a worker runs
them, in chunks of steps with a check for abandoning between chunks (issue
11), against one unbroken kernel call: 16 circling rule sets of 243 rules,
20 000 steps.
"""

from __future__ import annotations

import argparse
import itertools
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


def chunking(repeats: int) -> tuple[float, float, int]:
    """Robot-steps/s of long trials unbroken and in chunks, and the number of chunks."""
    combos = np.array(list(itertools.product((1, 2, 3), repeat=5)))
    circling = np.stack([np.column_stack([combos, np.full(len(combos), 13)])] * 16)
    maze = Maze(size=(10.0, 10.0), starts={"c": (5.0, 5.0, 0.0)})
    checks = []
    kwargs = {"max_steps": 20_000, "record_trajectory": False}
    unbroken = min(timed(lambda: run_trials(circling, maze, **kwargs)) for _ in range(repeats))
    chunked = min(
        timed(lambda: run_trials(circling, maze, **kwargs, abandon=lambda: bool(checks.append(1))))
        for _ in range(repeats)
    )
    return 16 * 20_000 / unbroken, 16 * 20_000 / chunked, len(checks) // repeats + 1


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
    unbroken, chunked, chunks = chunking(args.repeats)
    print(f"long trials, one kernel call: {unbroken:>12,.0f} robot-steps/s")
    ratio = chunked / unbroken
    print(f"long trials, {chunks} chunks:    {chunked:>12,.0f} robot-steps/s (ratio {ratio:.3f})")


if __name__ == "__main__":
    main()
