"""Mich1: the Michigan-style fuzzy classifier system of the paper (§4, Table 3).

The rules of one rule set are the population. Each generation the whole rule
set gets one trial; rule r's fitness is its activity A_r (summed firing
strength at or above τ) times the trial's distance D. The ``parents`` fittest
rules are kept (elitism; re-evaluated next generation) and the rest are
replaced by offspring of two roulette-wheel parent rules: with probability
``crossover`` the inputs before a random boundary between input fields come
from A and the rest from B, and the output from A or B with equal
probability; else a copy of A; then two-point mutation at ``mutation``.

Ask/tell: ``ask()`` gives the single rule set as (1, rules, 6); ``tell`` takes
its one TrialResult in a list.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coordinator.engines.engine import Engine, read_only_view
from coordinator.engines.operators import check_positive, check_probability, jit, mutate_rest, pick
from shared.rules import N_INPUT_MFS, N_OUTPUT_MFS, N_SENSORS, random_rule_set
from shared.sim import TrialResult


@dataclass(frozen=True)
class Mich1Config:
    """Table 3. rules: the population (rules in the one rule set); parents: rules kept."""

    rules: int = 200
    parents: int = 50
    crossover: float = 0.9
    mutation: float = 0.01
    n_input_mfs: int = N_INPUT_MFS
    n_output_mfs: int = N_OUTPUT_MFS

    def __post_init__(self) -> None:
        check_positive("mich1.rules", self.rules)
        check_positive("mich1.parents", self.parents)
        check_probability("mich1.crossover", self.crossover)
        check_probability("mich1.mutation", self.mutation)
        if self.parents >= self.rules:
            raise ValueError(f"mich1.parents ({self.parents}) must be fewer than mich1.rules ({self.rules})")


@jit
def offspring(parents, fitness, u, crossover):
    """Child rules (n, 6), before mutation, of parent rules (K, 6) with fitness (K,) >= 0.

    Per child: two roulette-wheel parent rules A and B; with probability
    ``crossover`` the inputs before a cut at a boundary between input fields
    (1..4) from A, the other inputs from B, and the output from A or B with
    equal probability; else a copy of A. u: (n, 5) uniform draws in [0, 1).
    """
    n = u.shape[0]
    wheel = np.cumsum(fitness)
    children = np.empty((n, parents.shape[1]), dtype=np.int64)
    for i in range(n):
        a, b = pick(wheel, u[i, 0]), pick(wheel, u[i, 1])
        crossed = u[i, 2] < crossover
        cut = 1 + min(int(u[i, 3] * (N_SENSORS - 1)), N_SENSORS - 2) if crossed else N_SENSORS
        for f in range(N_SENSORS):
            children[i, f] = parents[a if f < cut else b, f]
        children[i, N_SENSORS] = parents[b if crossed and u[i, 4] >= 0.5 else a, N_SENSORS]
    return children


class Mich1(Engine):
    """The Mich1 engine: seeded, pure, no I/O. ``genes``: the one rule set, (rules, 6)."""

    name = "mich1"
    config_class = Mich1Config

    def initial_genes(self) -> np.ndarray:
        c = self.config
        return random_rule_set(self.rng, c.rules, c.n_input_mfs, c.n_output_mfs)

    def ask(self) -> np.ndarray:
        """The single candidate of this generation: int64 (1, rules, 6), a read-only view."""
        return read_only_view(self.genes[None])

    @staticmethod
    def rule_fitness(result: TrialResult) -> np.ndarray:
        """Per-rule fitness (rules,): activity × D."""
        return result.activity * result.distance

    def tell(self, results: list[TrialResult]) -> None:
        """Take the rule set's one trial result and breed the next rule set."""
        c = self.config
        if len(results) != 1:
            raise ValueError(f"mich1 expects 1 result, got {len(results)}")
        fitness = self.rule_fitness(results[0])
        order = np.argsort(-fitness, kind="stable")[: c.parents]
        parents, parent_fitness = self.genes[order], fitness[order]
        n_children = c.rules - c.parents
        children = offspring(parents, parent_fitness, self.rng.random((n_children, 5)), c.crossover)
        mutate_rest(children, self.rng, c.mutation, -1, c.n_input_mfs, c.n_output_mfs)
        self.genes = np.concatenate([parents, children])
        self.generation += 1
