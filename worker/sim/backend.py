"""The simulated worker's backend: a request's valid candidates go through the batched run_trials."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from shared.maze import Maze
from shared.protocol import Request, check_candidate
from shared.sim import TrialResult, run_trial, run_trials

MAX_WORK = 10**10
"""Default budget of one request: most rule evaluations, and most ray-box tests (~40-60 s of one core)."""
MAX_TRAJECTORY_BYTES = 32 * 1024 * 1024
"""Most trajectory bytes one request may ask for (16 candidates x 175 000 steps)."""
MAX_RECORD_BYTES = 256 * 1024 * 1024
"""Most bytes of the trials' other per-step records: situations, and the blame window's strengths."""


class SimulatedBackend:
    """Evaluates every candidate of a request together; kind ``sim``."""

    kind = "sim"

    def __init__(self, max_work: int = MAX_WORK) -> None:
        self.max_work = max_work

    def warm_up(self) -> None:
        """Load (or compile) the trial kernel before announcing the worker."""
        run_trial(
            np.ones((1, 6), dtype=np.int64), Maze(size=(1, 1), starts={"c": (0.5, 0.5, 0.0)}), max_steps=2
        )

    def status(self) -> dict:
        """No fields beyond the serving loop's own."""
        return {}

    def check_budget(self, req: Request) -> None:
        """ValueError, one line, if the request asks for more work or memory than this worker allows.

        Work per robot-step: one evaluation per rule, and one ray-box test per sensor and obstacle
        (the walls count as one).
        """
        n, n_rules = req.rule_sets.shape[:2]
        what = f"{n} candidates x {req.max_steps} steps"
        rules = n * req.max_steps * n_rules
        rays = n * req.max_steps * len(req.robot.sensor_angles) * (len(req.maze.obstacles) + 1)
        if rules > self.max_work:
            raise ValueError(
                f"request needs {rules:.3g} rule evaluations ({what} x {n_rules} rules), "
                f"over this worker's budget of {self.max_work:.3g}"
            )
        if rays > self.max_work:
            raise ValueError(
                f"request needs {rays:.3g} ray-box tests ({what} x {len(req.robot.sensor_angles)} sensors x "
                f"{len(req.maze.obstacles) + 1} walls and obstacles), over this worker's budget of "
                f"{self.max_work:.3g}"
            )
        records = (
            8 * n * (req.max_steps + min(req.blame_window, req.max_steps) * n_rules) if req.credit else 0
        )
        if records > MAX_RECORD_BYTES:
            raise ValueError(
                f"request needs {records:.3g} bytes of per-step records ({what}, and a blame window of "
                f"{req.blame_window} steps x {n_rules} rules), over the limit of {MAX_RECORD_BYTES}"
            )
        if req.trajectories and n * req.max_steps * 12 > MAX_TRAJECTORY_BYTES:
            raise ValueError(
                f"request asks for trajectories of up to {n * req.max_steps * 12} bytes ({what} x 12), "
                f"over the limit of {MAX_TRAJECTORY_BYTES}; ask without trajectories"
            )

    def evaluate(self, req: Request, abandon: Callable[[], bool] | None = None) -> list[TrialResult | str]:
        """Per candidate a TrialResult, or the error string of an invalid rule set.

        ``abandon`` is polled between chunks of steps; when it returns True the trials stop
        with :class:`shared.sim.Abandoned`.
        """
        self.check_budget(req)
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
                credit=req.credit,
                blame_window=req.blame_window,
                abandon=abandon,
            )
            for i, result in zip(valid, results):
                outcomes[i] = result
        return outcomes
