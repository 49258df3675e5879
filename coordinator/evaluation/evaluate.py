"""Evaluators: how a generation's candidates become TrialResults.

An evaluator takes rule sets (B, R, 6) and their seeds (B,) and returns B
TrialResults in the same order. :class:`InProcessEvaluator` runs them through
the batched ``run_trials`` inside the coordinator (the no-network mode); the
zenoh evaluator (``coordinator.evaluation.dispatch``) sends them to workers. Both honour
the same trial contract, fixed per run by a :class:`TrialSpec`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from shared.credit import BLAME_WINDOW
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.sim import ADEQUATE_FRACTION, Robot, TrialResult, run_trials


class Interrupted(Exception):
    """The evaluation was abandoned because the run was asked to stop."""


@dataclass(frozen=True)
class TrialSpec:
    """The fixed part of every trial of a run: where, from where, with what robot and FLS.

    blame_window: steps before a collision whose taking-part rules are blamed; adequate_fraction:
    of the maze's diagonal, for an adequate trial (the run keeps the first); credit: trials report
    per-rule credit (the engine's ``needs_credit``).
    """

    maze: Maze
    start: str | None
    robot: Robot
    fuzzy: FuzzySystem
    max_steps: int
    blame_window: int = BLAME_WINDOW
    adequate_fraction: float = ADEQUATE_FRACTION
    credit: bool = True


IN_PROCESS = "in-process"
"""Who produced a result evaluated in the coordinator itself (trusted)."""


class Evaluator(Protocol):
    served_by: list[str]
    """After :meth:`evaluate`: who produced each result (a worker id, or :data:`IN_PROCESS`)."""

    def evaluate(self, rule_sets: np.ndarray, seeds: np.ndarray) -> list[TrialResult]: ...

    def close(self) -> None: ...


class InProcessEvaluator:
    """Evaluate in this process through the batched, compiled ``run_trials``."""

    def __init__(self, spec: TrialSpec) -> None:
        self.spec = spec
        self.served_by: list[str] = []

    def evaluate(self, rule_sets: np.ndarray, seeds: np.ndarray) -> list[TrialResult]:
        s = self.spec
        self.served_by = [IN_PROCESS] * len(rule_sets)
        return run_trials(
            rule_sets, s.maze, start=s.start, seeds=seeds, robot=s.robot, fuzzy=s.fuzzy,
            max_steps=s.max_steps, credit=s.credit, blame_window=s.blame_window,
        )  # fmt: skip

    def close(self) -> None:
        pass
