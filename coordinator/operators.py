"""Genetic operators both engines share (paper Tables 2 and 3), and their checks.

Each engine draws the uniform random numbers a generation needs with two
``Generator.random`` calls (selection and crossover; mutation) and hands them to
compiled loops that consume them in a fixed order, so a seeded engine is
reproducible and its checkpoint (the Generator's state) resumes it exactly.
(Dozens of small numpy calls per generation cost more than the breeding itself;
and the loops take whole arrays, as numba reference-counts array arguments per call.)
"""

from __future__ import annotations

import numba
import numpy as np

from shared.rules import N_SENSORS

MUTATION_UNIFORMS = 5
"""Uniform draws one rule's two-point mutation consumes."""

jit = numba.njit(cache=True, nogil=True)


@jit
def pick(wheel, u):
    """Roulette wheel: the index whose slice of the cumulative fitness ``wheel`` holds u·total.

    u in [0, 1). All-zero fitness picks uniformly.
    """
    n = wheel.shape[0]
    total = wheel[n - 1]
    if total <= 0.0:
        return min(int(u * n), n - 1)
    x = u * total
    lo, hi = 0, n - 1  # the first index whose cumulative fitness exceeds x
    while lo < hi:
        mid = (lo + hi) // 2
        if wheel[mid] > x:
            hi = mid
        else:
            lo = mid + 1
    return lo


@jit
def mutate(rules, u, rate, n_input_mfs, n_output_mfs):
    """Two-point mutation of every rule of ``rules`` (N, 6) in place, each point with p = ``rate``.

    Point 1: one randomly chosen input field gets a different random input MF id.
    Point 2: the output field gets a different random output MF id.
    u: (N, MUTATION_UNIFORMS) uniform draws in [0, 1).
    """
    for row in range(rules.shape[0]):
        if u[row, 0] < rate:
            field = min(int(u[row, 1] * N_SENSORS), N_SENSORS - 1)
            rules[row, field] = (rules[row, field] + int(u[row, 2] * (n_input_mfs - 1))) % n_input_mfs + 1
        if u[row, 3] < rate:
            old = rules[row, N_SENSORS]
            rules[row, N_SENSORS] = (old + int(u[row, 4] * (n_output_mfs - 1))) % n_output_mfs + 1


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
