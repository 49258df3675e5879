"""Mich1 credit assignments against Pitt1: runs reaching an adequate trial, and trials to get there.

Every variant of ``mich1.credit`` (and any parameter settings given) runs on seeds 1..N, in
process, for at most G generations on each maze; Pitt1 runs on the same seeds as the baseline.
Prints one table row per (maze, algorithm/variant): adequate runs out of N, and the median
and quartiles of trials to the first adequate trial (a run that never got there counts as
never, so the median is "never" once half the runs fail). Pitt1 runs at most 50 generations
(``--pitt1-generations``).

    python benchmarks/mich1_credit.py                      # all variants, 20 seeds, 50 generations
    python benchmarks/mich1_credit.py --mazes warehouse/open warehouse/closed --generations 200
    python benchmarks/mich1_credit.py --variants zcs paper --mazes corridor --seeds 5
    python benchmarks/mich1_credit.py --variants "zcs rate=0.3 covering=20"
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from coordinator.engines.mich1 import CREDITS, Mich1, Mich1Config
from coordinator.engines.operators import trial_seeds
from coordinator.engines.pitt1 import Pitt1
from shared.maze import Maze
from shared.sim import is_adequate, run_trials

MAZES = ("corridor", "warehouse/open", "warehouse/closed")


def first_adequate(
    engine, maze: Maze, start: str | None, seed: int, generations: int, trial: dict
) -> int | None:
    """Trials run up to and including the first adequate one, or None within ``generations``.

    trial: run_trials keywords (blame_window)."""
    trials = 0
    for generation in range(generations):
        candidates = engine.ask()
        results = run_trials(
            candidates, maze, start=start, seeds=trial_seeds(seed, generation, len(candidates)),
            record_trajectory=False, **trial,
        )  # fmt: skip
        engine.tell(results)
        trials += len(results)
        if any(is_adequate(r, maze) for r in results):
            return trials
    return None


TRIAL_KEYS = {"blame_window": int}
"""[trial] keys a variant may set."""


def parse_variant(text: str) -> tuple[Mich1Config | None, dict]:
    """'pitt1', or a Mich1 credit name, each followed by key=value settings of Mich1Config or
    TRIAL_KEYS: (the Mich1 config or None for Pitt1, run_trials keywords)."""
    name, *settings = text.split()
    values: dict = {"credit": name}
    trial: dict = {}
    for setting in settings:
        key, value = setting.split("=")
        if key in TRIAL_KEYS:
            trial[key] = TRIAL_KEYS[key](value)
        else:
            values[key] = type(getattr(Mich1Config(), key))(value)
    return (None if name == "pitt1" else Mich1Config(**values)), trial


def quartiles(trials: list[int | None]) -> str:
    """Median [25 %, 75 %] of trials to adequate, a failed run counting as never (as animat report)."""
    values = np.array([np.inf if t is None else t for t in trials])
    with np.errstate(invalid="ignore"):
        q1, q2, q3 = np.nan_to_num(np.percentile(values, [25, 50, 75]), nan=np.inf, posinf=np.inf)
    show = lambda v: "never" if np.isinf(v) else f"{v:.0f}"  # noqa: E731
    return f"{show(q2)} [{show(q1)}, {show(q3)}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variants", nargs="+", default=["pitt1", *CREDITS],
                        help="pitt1 and/or Mich1 credit names with optional key=value settings")  # fmt: skip
    parser.add_argument("--mazes", nargs="+", default=list(MAZES), help="maze or maze/start")
    parser.add_argument("--seeds", type=int, default=20, help="seeds 1..N")
    parser.add_argument("--generations", type=int, default=50, help="generation limit of a Mich1 run")
    parser.add_argument("--pitt1-generations", type=int, default=50, help="generation limit of a Pitt1 run")
    args = parser.parse_args()
    print("| maze | algorithm, credit | adequate runs | trials to adequate, median [quartiles] | s |")
    print("|---|---|---|---|---|")
    for maze_start in args.mazes:
        maze_name, _, start = maze_start.partition("/")
        maze = Maze.builtin(maze_name)
        for text in args.variants:
            config, trial = parse_variant(text)
            started = time.perf_counter()
            trials = []
            for seed in range(1, args.seeds + 1):
                engine = Pitt1(seed=seed) if config is None else Mich1(config, seed=seed)
                limit = args.pitt1_generations if config is None else args.generations
                trials.append(first_adequate(engine, maze, start or None, seed, limit, trial))
            reached = sum(t is not None for t in trials)
            print(
                f"| {maze_start} | {text} | {reached}/{args.seeds} | {quartiles(trials)} | "
                f"{time.perf_counter() - started:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
