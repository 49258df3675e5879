"""Pitt1: the Pittsburgh-style fuzzy classifier system of the paper (§3, Table 2).

A population of whole rule sets. Each generation every rule set gets one trial;
its fitness is the trial's distance D. The best is copied unchanged into the
next generation (elitism; it is re-evaluated there); every other member is an
offspring of two roulette-wheel parents: with probability ``crossover`` a
single-point crossover at a boundary between whole rules (head of A, tail of
B), else a copy of A; then two-point mutation at ``mutation`` per point.

Ask/tell: ``ask()`` gives the (population, rules, 6) candidates of this
generation, ``tell(results)`` takes their TrialResults in the same order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coordinator.engine import Engine
from coordinator.operators import check_positive, check_probability, mutate, roulette
from shared.rules import N_INPUT_MFS, N_OUTPUT_MFS, random_rule_set
from shared.sim import TrialResult


@dataclass(frozen=True)
class Pitt1Config:
    """Table 2. population: rule sets; rules: rules per set; probabilities per offspring / point."""

    population: int = 40
    rules: int = 50
    crossover: float = 0.9
    mutation: float = 0.01
    n_input_mfs: int = N_INPUT_MFS
    n_output_mfs: int = N_OUTPUT_MFS

    def __post_init__(self) -> None:
        check_positive("pitt1.population", self.population)
        check_positive("pitt1.rules", self.rules)
        check_probability("pitt1.crossover", self.crossover)
        check_probability("pitt1.mutation", self.mutation)
        if self.population < 2:
            raise ValueError(f"pitt1.population must be at least 2, got {self.population}")


def crossover(rng: np.random.Generator, a: np.ndarray, b: np.ndarray, rate: float) -> np.ndarray:
    """Children (n, R, 6) of parent rule sets a, b (n, R, 6).

    With probability ``rate`` the head of a (rules before a cut 1..R-1) and the
    tail of b; else a copy of a. Cuts fall only between whole rules.
    """
    n, n_rules = a.shape[:2]
    cross = rng.random(n) < rate
    cut = rng.integers(1, n_rules, n) if n_rules > 1 else np.full(n, n_rules)
    take_a = (np.arange(n_rules)[None, :] < cut[:, None]) | ~cross[:, None]
    return np.where(take_a[..., None], a, b)


class Pitt1(Engine):
    """The Pitt1 engine: seeded, pure, no I/O. ``genes``: the population, (population, rules, 6)."""

    name = "pitt1"
    config_class = Pitt1Config

    def __init__(self, config: Pitt1Config | None = None, seed: int = 0) -> None:
        super().__init__(config, seed)

    def initial_genes(self) -> np.ndarray:
        c = self.config
        return random_rule_set(self.rng, c.rules, c.n_input_mfs, c.n_output_mfs, size=(c.population,))

    def ask(self) -> np.ndarray:
        """The candidates of this generation: int64 (population, rules, 6)."""
        return self.genes.copy()

    def tell(self, results: list[TrialResult]) -> None:
        """Take the candidates' trial results (same order) and breed the next generation."""
        c = self.config
        if len(results) != c.population:
            raise ValueError(f"pitt1 expects {c.population} results, got {len(results)}")
        fitness = np.array([r.fitness for r in results])
        pop = self.genes
        n_children = c.population - 1
        parents = roulette(self.rng, fitness, (n_children, 2))
        children = crossover(self.rng, pop[parents[:, 0]], pop[parents[:, 1]], c.crossover)
        children = mutate(self.rng, children, c.mutation, c.n_input_mfs, c.n_output_mfs)
        elite = pop[int(np.argmax(fitness))]
        self.genes = np.concatenate([elite[None], children])
        self.generation += 1
