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

CREDITS = ("paper", "progress", "strength", "zcs", "niche")
"""Mich1 credit assignments (docs/model.md, "Mich1 credit"): the paper's activity × D; per-trial
progress minus blame; a persistent strength moved by progress minus blame; strength plus covering;
strength plus covering, selected on strength shared among the rules of one antecedent."""


@dataclass(frozen=True)
class Mich1Config:
    """Table 3 and the credit assignment. rules: the population (rules in the one rule set);
    parents: rules kept; credit: one of CREDITS; rate: strength learning rate β; blame_weight:
    λ, m of progress one unit of blame cancels; covering: most new rules per trial (zcs, niche)."""

    rules: int = 200
    parents: int = 50
    crossover: float = 0.9
    mutation: float = 0.01
    n_input_mfs: int = N_INPUT_MFS
    n_output_mfs: int = N_OUTPUT_MFS
    credit: str = "zcs"
    rate: float = 0.5
    blame_weight: float = 0.01
    covering: int = 10

    @property
    def needs_credit(self) -> bool:
        """Whether trials must report per-rule credit (``shared.credit``): every credit but the
        paper's activity × D."""
        return self.credit != "paper"

    @property
    def trials_per_generation(self) -> int:
        """One: the rules of the one rule set are the population."""
        return 1

    def __post_init__(self) -> None:
        check_positive("mich1.rules", self.rules)
        check_positive("mich1.parents", self.parents)
        check_probability("mich1.crossover", self.crossover)
        check_probability("mich1.mutation", self.mutation)
        check_probability("mich1.rate", self.rate)
        if self.parents >= self.rules:
            raise ValueError(f"mich1.parents ({self.parents}) must be fewer than mich1.rules ({self.rules})")
        if self.credit not in CREDITS:
            raise ValueError(f"mich1.credit must be one of {', '.join(CREDITS)}, got {self.credit!r}")
        if isinstance(self.blame_weight, bool) or not (
            isinstance(self.blame_weight, (int, float)) and self.blame_weight >= 0
        ):
            raise ValueError(f"mich1.blame_weight must be a number >= 0 (m), got {self.blame_weight!r}")
        if isinstance(self.covering, bool) or not isinstance(self.covering, int) or self.covering < 0:
            raise ValueError(f"mich1.covering must be an integer >= 0, got {self.covering!r}")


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


def niche_sizes(rules: np.ndarray) -> np.ndarray:
    """Per rule (R,): how many rules of the set (R, 6) have its antecedent (its five input fields)."""
    _, index, counts = np.unique(rules[:, :N_SENSORS], axis=0, return_inverse=True, return_counts=True)
    return counts[index.ravel()]


class Mich1(Engine):
    """The Mich1 engine: seeded, pure, no I/O. ``genes``: the one rule set, (rules, 6);
    ``strength``: (rules,) each rule's persistent strength (credits strength, zcs and niche)."""

    name = "mich1"
    config_class = Mich1Config
    generations = 200
    settings = ("rules", "parents")
    summary = "Michigan-style GA: the rules of one rule set evolve (paper §4)"

    def __init__(self, config=None, seed: int = 0) -> None:
        super().__init__(config, seed)
        self.strength = np.zeros(self.config.rules)

    def initial_genes(self) -> np.ndarray:
        c = self.config
        return random_rule_set(self.rng, c.rules, c.n_input_mfs, c.n_output_mfs)

    def ask(self) -> np.ndarray:
        """The single candidate of this generation: int64 (1, rules, 6), a read-only view."""
        return read_only_view(self.genes[None])

    @staticmethod
    def rule_fitness(result: TrialResult) -> np.ndarray:
        """The paper's per-rule fitness (rules,): activity × D."""
        return result.activity * result.distance

    def payoff(self, result: TrialResult) -> np.ndarray:
        """Per rule (rules,): progress − λ·blame, m."""
        if len(result.progress) != self.config.rules or len(result.blame) != self.config.rules:
            raise ValueError(
                f"mich1.credit {self.config.credit!r} needs the trial's per-rule progress and blame, "
                "which this trial did not report"
            )
        return result.progress - self.config.blame_weight * result.blame

    def reinforce(self, result: TrialResult) -> None:
        """Move the strength of each rule that took part toward its payoff per unit activity, at rate β.

        Rules that did not fire keep their strength: a trial that never met their situation says
        nothing about them.
        """
        fired = result.activity > 0
        target = self.payoff(result)[fired] / result.activity[fired]
        self.strength[fired] += self.config.rate * (target - self.strength[fired])

    def cover(self, children: np.ndarray, result: TrialResult) -> None:
        """Covering: the most-visited situations in which no rule took part become the last children,
        each with a random output MF id (at most ``covering`` of them)."""
        c = self.config
        n = min(c.covering, len(result.uncovered), len(children))
        if n == 0:
            return
        order = np.argsort(-result.uncovered_steps, kind="stable")[:n]
        children[len(children) - n :, :N_SENSORS] = result.uncovered[order]
        children[len(children) - n :, N_SENSORS] = self.rng.integers(1, c.n_output_mfs + 1, n)

    def tell(self, results: list[TrialResult]) -> None:
        """Take the rule set's one trial result, credit its rules and breed the next rule set."""
        c = self.config
        if len(results) != 1:
            raise ValueError(f"mich1 expects 1 result, got {len(results)}")
        result = results[0]
        if c.credit == "paper":
            fitness = self.rule_fitness(result)
        elif c.credit == "progress":
            fitness = self.payoff(result)
        else:
            self.reinforce(result)
            fitness = self.strength / niche_sizes(self.genes) if c.credit == "niche" else self.strength
        order = np.argsort(-fitness, kind="stable")[: c.parents]
        parents, parent_fitness = self.genes[order], fitness[order]
        n_children = c.rules - c.parents
        wheel = parent_fitness - min(parent_fitness.min(), 0.0)
        children = offspring(parents, wheel, self.rng.random((n_children, 5)), c.crossover)
        mutate_rest(children, self.rng, c.mutation, -1, c.n_input_mfs, c.n_output_mfs)
        if c.credit in ("zcs", "niche"):
            self.cover(children, result)
        kept = self.strength[order]
        self.strength = np.concatenate([kept, np.full(n_children, kept.mean())])
        self.genes = np.concatenate([parents, children])
        self.generation += 1

    def state(self) -> dict:
        return {**super().state(), "strength": self.strength.tolist()}

    @classmethod
    def from_state(cls, state: dict):
        engine = super().from_state(state)
        engine.strength = np.array(state["strength"], dtype=np.float64)
        return engine
