"""Genetic operators both engines share (paper Tables 2 and 3), and engine-state helpers.

All functions are pure over numpy arrays and draw only from the Generator
they are given, in a fixed order, so a seeded engine is reproducible.
"""

from __future__ import annotations

import numpy as np

from shared.rules import N_SENSORS


def roulette(rng: np.random.Generator, fitness: np.ndarray, size: tuple[int, ...]) -> np.ndarray:
    """Indices drawn with probability ∝ fitness (>= 0); all-zero fitness picks uniformly."""
    fitness = np.asarray(fitness, dtype=float)
    wheel = np.cumsum(fitness)
    if wheel[-1] <= 0:
        return rng.integers(0, len(fitness), size)
    return np.searchsorted(wheel, rng.random(size) * wheel[-1], side="right").clip(max=len(fitness) - 1)


def mutate(
    rng: np.random.Generator, rules: np.ndarray, rate: float, n_input_mfs: int, n_output_mfs: int
) -> np.ndarray:
    """Two-point mutation of rules (..., 6), each point with probability ``rate`` per rule.

    Point 1: one randomly chosen input field gets a different random input MF id.
    Point 2: the output field gets a different random output MF id.
    """
    out = rules.copy()
    lead = rules.shape[:-1]
    hit_input = np.nonzero(rng.random(lead) < rate)
    hit_output = np.nonzero(rng.random(lead) < rate)
    field = rng.integers(0, N_SENSORS, len(hit_input[0]))
    where = (*hit_input, field)
    out[where] = (out[where] - 1 + rng.integers(1, n_input_mfs, len(field))) % n_input_mfs + 1
    where = (*hit_output, np.full(len(hit_output[0]), N_SENSORS))
    out[where] = (out[where] - 1 + rng.integers(1, n_output_mfs, len(where[0]))) % n_output_mfs + 1
    return out


def check_probability(name: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} is a probability and must lie in [0, 1], got {value}")


def check_positive(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def trial_seeds(run_seed: int, generation: int, n: int) -> np.ndarray:
    """Per-candidate trial seeds (n,) int64 in [0, 2**32) from the run's seed, generation and index.

    Independent of which worker runs a trial, so results never depend on dispatch.
    """
    return np.array(
        [np.random.SeedSequence([run_seed, generation, i]).generate_state(1)[0] for i in range(n)],
        dtype=np.int64,
    )
