"""Random search: the baseline an evolutionary method must beat (not in the paper).

Each generation is ``population`` rule sets of ``rules`` rules drawn afresh and
uniformly (as Pitt1's initial population is), one trial each: Pitt1's trial
budget with no selection, crossover or mutation. The results change nothing
that follows; the best rule set ever found is the run's (``best.json``), kept as
for every engine.

Ask/tell: ``ask()`` gives the (population, rules, 6) candidates of this
generation, ``tell(results)`` takes their results in the same order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coordinator.engines.engine import Engine, read_only_view
from coordinator.engines.operators import check_positive
from shared.rules import N_INPUT_MFS, N_OUTPUT_MFS, random_rule_set


@dataclass(frozen=True)
class RandomSearchConfig:
    """population: rule sets a generation (Pitt1's 40); rules: rules per set (Pitt1's 50)."""

    population: int = 40
    rules: int = 50
    n_input_mfs: int = N_INPUT_MFS
    n_output_mfs: int = N_OUTPUT_MFS

    def __post_init__(self) -> None:
        check_positive("random.population", self.population)
        check_positive("random.rules", self.rules)

    @property
    def needs_credit(self) -> bool:
        """Random search reads no result at all: its trials need no per-rule credit."""
        return False

    @property
    def trials_per_generation(self) -> int:
        return self.population


class RandomSearch(Engine):
    """The random-search engine: seeded, pure, no I/O. ``genes``: this generation's rule sets,
    (population, rules, 6)."""

    name = "random"
    config_class = RandomSearchConfig
    generations = 50
    settings = ("population", "rules")
    summary = "random search: fresh random rule sets every generation (a baseline)"

    def initial_genes(self) -> np.ndarray:
        c = self.config
        return random_rule_set(self.rng, c.rules, c.n_input_mfs, c.n_output_mfs, size=(c.population,))

    def ask(self) -> np.ndarray:
        """The candidates of this generation: int64 (population, rules, 6), a read-only view."""
        return read_only_view(self.genes)

    def tell(self, results: list) -> None:
        """Take the candidates' results (same order; only their number is read) and draw the next
        generation."""
        if len(results) != self.config.population:
            raise ValueError(f"random expects {self.config.population} results, got {len(results)}")
        self.genes = self.initial_genes()
        self.generation += 1
