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

from coordinator.engines.engine import Engine, read_only_view
from coordinator.engines.operators import (
    check_positive,
    check_probability,
    jit,
    mutate,
    mutate_rest,
    mutation_uniforms,
    pick,
)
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

    @property
    def needs_credit(self) -> bool:
        """Pitt1 selects on D alone: its trials need no per-rule credit (``shared.credit``)."""
        return False

    @property
    def trials_per_generation(self) -> int:
        return self.population


@jit
def offspring(population, fitness, u, crossover):
    """Children (n, R, 6), before mutation, of ``population`` (P, R, 6) with fitness (P,) >= 0.

    Per child: two roulette-wheel parents A and B; with probability ``crossover``
    the head of A (rules before a cut 1..R-1) and the tail of B, else a copy of A.
    u: (n, 4) uniform draws in [0, 1).
    """
    n, n_rules, n_fields = u.shape[0], population.shape[1], population.shape[2]
    wheel = np.cumsum(fitness)
    children = np.empty((n, n_rules, n_fields), dtype=np.int64)
    for i in range(n):
        a, b = pick(wheel, u[i, 0]), pick(wheel, u[i, 1])
        cut = n_rules
        if u[i, 2] < crossover and n_rules > 1:
            cut = 1 + min(int(u[i, 3] * (n_rules - 1)), n_rules - 2)
        for r in range(n_rules):
            source = a if r < cut else b
            for f in range(n_fields):
                children[i, r, f] = population[source, r, f]
    return children


@jit
def next_population(population, fitness, selection, mutation, crossover, rate, n_input_mfs, n_output_mfs):
    """The next generation (P, R, 6), the elite (first of the fittest) unchanged, then P - 1 mutated
    offspring; and the mutation point reached (see ``mutate``). selection: (P - 1, 4) uniforms;
    mutation: flat uniforms.
    """
    children = offspring(population, fitness, selection, crossover)
    flat = children.reshape((-1, population.shape[2]))
    reached = mutate(flat, mutation, rate, -1, n_input_mfs, n_output_mfs)
    out = np.empty_like(population)
    out[0] = population[np.argmax(fitness)]
    out[1:] = children
    return out, reached


class Pitt1(Engine):
    """The Pitt1 engine: seeded, pure, no I/O. ``genes``: the population, (population, rules, 6)."""

    name = "pitt1"
    config_class = Pitt1Config
    generations = 50
    settings = ("population", "rules")
    summary = "Pittsburgh-style GA: a population of whole rule sets (paper §3)"

    def initial_genes(self) -> np.ndarray:
        c = self.config
        return random_rule_set(self.rng, c.rules, c.n_input_mfs, c.n_output_mfs, size=(c.population,))

    def ask(self) -> np.ndarray:
        """The candidates of this generation: int64 (population, rules, 6), a read-only view."""
        return read_only_view(self.genes)

    def tell(self, results: list[TrialResult]) -> None:
        """Take the candidates' trial results (same order) and breed the next generation."""
        c = self.config
        if len(results) != c.population:
            raise ValueError(f"pitt1 expects {c.population} results, got {len(results)}")
        fitness = np.fromiter((r.fitness for r in results), float, len(results))
        n_children = c.population - 1
        # one Generator call: each costs more than the breeding
        u = self.rng.random(n_children * 4 + mutation_uniforms(n_children * c.rules, c.mutation))
        self.genes, reached = next_population(
            self.genes, fitness, u[: n_children * 4].reshape(n_children, 4), u[n_children * 4 :],
            c.crossover, c.mutation, c.n_input_mfs, c.n_output_mfs,
        )  # fmt: skip
        rules = self.genes[1:].reshape(-1, self.genes.shape[-1])
        mutate_rest(rules, self.rng, c.mutation, reached, c.n_input_mfs, c.n_output_mfs)
        self.generation += 1
