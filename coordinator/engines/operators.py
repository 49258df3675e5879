"""Genetic operators both engines share (paper Tables 2 and 3), and their checks.

Each engine draws the uniform random numbers a generation needs from its own
``Generator`` in few calls (Pitt1: one for selection, crossover and mutation;
Mich1: one for selection and crossover, one for mutation; a further call only in
the rare case that mutation needs more) and hands them to compiled loops that
consume them in a fixed order, so a seeded engine is reproducible and its
checkpoint (the Generator's state) resumes it exactly.
(Dozens of small numpy calls per generation cost more than the breeding itself;
and the loops take whole arrays, as numba reference-counts array arguments per call.)
"""

from __future__ import annotations

import math

import numba
import numpy as np

from shared.rules import N_SENSORS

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


MUTATION_DRAWS = 3
"""Uniforms one mutated point consumes: the geometric gap to it, then two for its new MF id."""


def mutation_uniforms(n_rules: int, rate: float) -> int:
    """Uniforms one draw for :func:`mutate` holds: MUTATION_DRAWS for each point of the mean count
    mutated over 2·n_rules points, plus 8 sd."""
    mean = 2 * n_rules * rate
    return int(mean + 8 * math.sqrt(mean) + 16) * MUTATION_DRAWS


@jit
def mutate(rules, u, rate, reached, n_input_mfs, n_output_mfs):
    """Two-point mutation of ``rules`` (N, 6) in place: each of the 2N points mutates with p = ``rate``.

    Point p is rule p // 2's input point (p even: one random input field gets a
    different random input MF id) or its output point (p odd: a different output MF
    id). The mutated points are the successes of 2N Bernoulli trials, reached by
    geometric gaps (inverse CDF), so the cost grows with the points mutated, not N.
    Each consumes MUTATION_DRAWS of the flat uniforms ``u``, from the point after
    ``reached`` (-1 at first). Returns the point reached: >= 2N when done, less when
    ``u`` ran out (:func:`mutate_rest` goes on).
    """
    n_points = 2 * rules.shape[0]
    if rate <= 0.0:
        return n_points
    log_q = np.log1p(-rate) if rate < 1.0 else -np.inf
    point = reached
    for i in range(u.shape[0] // MUTATION_DRAWS):
        point += 1 + int(min(np.log1p(-u[MUTATION_DRAWS * i]) / log_q, n_points))
        if point >= n_points:
            return point
        row, a, b = point // 2, u[MUTATION_DRAWS * i + 1], u[MUTATION_DRAWS * i + 2]
        if point % 2 == 0:
            field = min(int(a * N_SENSORS), N_SENSORS - 1)
            rules[row, field] = (rules[row, field] + int(b * (n_input_mfs - 1))) % n_input_mfs + 1
        else:
            old = rules[row, N_SENSORS]
            rules[row, N_SENSORS] = (old + int(a * (n_output_mfs - 1))) % n_output_mfs + 1
    return point


def mutate_rest(
    rules: np.ndarray,
    rng: np.random.Generator,
    rate: float,
    reached: int,
    n_input_mfs: int,
    n_output_mfs: int,
) -> None:
    """Go on with :func:`mutate` from point ``reached`` (-1: all of it), drawing uniforms from ``rng``."""
    n_uniforms = mutation_uniforms(rules.shape[0], rate)
    while reached < 2 * rules.shape[0]:
        reached = mutate(rules, rng.random(n_uniforms), rate, reached, n_input_mfs, n_output_mfs)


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
