"""The simulated worker's backend: a request's valid candidates go through the batched run_trials."""

from __future__ import annotations

import numpy as np

from shared.maze import Maze
from shared.protocol import Request, check_candidate
from shared.sim import TrialResult, run_trial, run_trials


class SimulatedBackend:
    """Evaluates every candidate of a request together; kind ``sim``."""

    kind = "sim"

    def warm_up(self) -> None:
        """Load (or compile) the trial kernel before announcing the worker."""
        run_trial(
            np.ones((1, 6), dtype=np.int64), Maze(size=(1, 1), starts={"c": (0.5, 0.5, 0.0)}), max_steps=2
        )

    def status(self) -> dict:
        """No fields beyond the serving loop's own."""
        return {}

    def evaluate(self, req: Request) -> list[TrialResult | str]:
        """Per candidate a TrialResult, or the error string of an invalid rule set."""
        outcomes: list[TrialResult | str | None] = [
            check_candidate(req, i) for i in range(len(req.rule_sets))
        ]
        valid = [i for i, error in enumerate(outcomes) if error is None]
        if valid:
            results = run_trials(
                req.rule_sets[valid],
                req.maze,
                start=req.start,
                seeds=req.seeds[valid],
                robot=req.robot,
                fuzzy=req.fuzzy,
                max_steps=req.max_steps,
                record_trajectory=req.trajectories,
                blame_window=req.blame_window,
            )
            for i, result in zip(valid, results):
                outcomes[i] = result
        return outcomes
