"""Checking workers' trial results: every result for plausibility, and by exact re-evaluation.

Simulated trials are deterministic (docs/protocol.md §9): a result re-evaluated
on another worker or in this process must be identical, field by field. By
default every result a simulated worker gives is re-evaluated on another worker
(``share`` 1): each can change what the engine does next (Pitt1's roulette wheel
weighs them all), so only then does a run beside any liar equal ``--in-process``;
it costs a second trial per candidate. A smaller share re-evaluates
(:func:`verification_sample`) the generation's best and its best adequate trial
(the ones a run keeps, as best.json, adequate.json and generations/NNNN.json),
every result of a worker still on probation, and a random share of the rest: a
lie outside that sample changes the run until its liar is caught. The share is
drawn from a generator seeded from the operating system's entropy, never from
anything in a request, so that no worker can tell which of its results will be
re-evaluated. Workers the coordinator started itself (``trust``: its local
workers, on a network of its own) are trusted as this process is: only the kept
results' trajectories are fetched. A real robot's trials are not repeatable, so
its results are only checked for plausibility.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from coordinator.evaluation.evaluate import IN_PROCESS, TrialSpec
from coordinator.evaluation.workers import WorkerTable
from shared.sim import TrialResult, best_index, is_adequate

VERIFY_SHARE = 1.0
"""Default share of a generation's results re-evaluated (besides the kept ones): all of them."""

PROBATION = 4
"""Every result of a worker is re-evaluated until this many of its results were confirmed."""


def plausibility_error(result: TrialResult, spec: TrialSpec, n_rules: int) -> str | None:
    """Why ``result`` cannot be a trial of ``spec`` with ``n_rules`` rules, or None if it can."""
    if not (math.isfinite(result.distance) and math.isfinite(result.fitness)):
        return f"non-finite fitness {result.fitness!r} or D {result.distance!r}"
    for name in ("activity", "progress", "blame") if spec.credit else ("activity",):
        values = getattr(result, name)
        if len(values) != n_rules or not np.all(np.isfinite(values)):
            return f"{name} must be {n_rules} finite numbers"
    if not spec.credit and (len(result.progress) or len(result.blame) or len(result.uncovered)):
        return "per-rule credit the run did not ask for"
    if not 0 <= result.distance <= spec.maze.diagonal:
        return f"D {result.distance!r} m outside 0..{spec.maze.diagonal:g} m (the maze's diagonal)"
    if not 1 <= result.steps <= spec.max_steps:
        return f"steps {result.steps} outside 1..{spec.max_steps}"
    return None


_COMPARED = ("distance", "fitness", "collided", "steps", "seed")
_COMPARED_ARRAYS = ("activity", "progress", "blame", "uncovered", "uncovered_steps")


def same_trial(a: TrialResult, b: TrialResult) -> bool:
    """Whether two results of one candidate agree exactly (everything but the trajectory)."""
    return all(getattr(a, f) == getattr(b, f) for f in _COMPARED) and all(
        np.array_equal(getattr(a, f), getattr(b, f)) for f in _COMPARED_ARRAYS
    )


def kept_indices(results: list[TrialResult], spec: TrialSpec) -> set[int]:
    """The results a run keeps with their trajectories: the best, and the best adequate one."""
    kept = {best_index(results)}
    adequate = [is_adequate(r, spec.maze, spec.max_steps, spec.adequate_fraction) for r in results]
    if any(adequate):
        kept.add(best_index(results, adequate))
    return kept


def random_share(n: int, share: float, rng: np.random.Generator) -> set[int]:
    """ceil(share × n) distinct indices of n results, drawn by ``rng``."""
    k = min(n, math.ceil(share * n)) if share > 0 else 0
    if k == n:
        return set(range(n))  # what drawing all n would give, without a draw
    if not k:
        return set()
    return {int(i) for i in rng.choice(n, size=k, replace=False)}


def verification_sample(
    results: list[TrialResult], spec: TrialSpec, drawn: set[int], on_probation: set[int]
) -> set[int]:
    """Indices of the results to re-evaluate: the kept ones, ``on_probation``, and ``drawn``."""
    return kept_indices(results, spec) | on_probation | drawn


class Verifier:
    """Chooses a generation's results to re-evaluate and judges the re-evaluations.

    Results come with ``by``, who produced each (a worker id or :data:`IN_PROCESS`). Only a
    simulated worker's results are re-evaluated, unless ``trust``; this process's are trusted.
    rng: draws the random share (default: seeded from the operating system's entropy).
    """

    def __init__(
        self,
        spec: TrialSpec,
        table: WorkerTable,
        share: float = VERIFY_SHARE,
        probation: int = PROBATION,
        trust: bool = False,
        rng: np.random.Generator | None = None,
    ):
        self.spec = spec
        self.table = table
        self.share = share
        self.probation = probation
        self.trust = trust
        self.rng = rng if rng is not None else np.random.default_rng()
        self._drawn: set[int] = set()

    def begin(self, n: int) -> set[int]:
        """Start a generation of n candidates: draw its random share; returns the candidates whose
        results will be re-evaluated whatever they are (if a simulated worker gives them): the
        share, and a lone candidate (kept: the best)."""
        if self.trust:
            self._drawn = set()
            return set()
        self._drawn = random_share(n, self.share, self.rng)
        return self._drawn | ({0} if n == 1 else set())

    def repeatable(self, wid: str) -> bool:
        """Whether a result of ``wid`` is to be checked by re-evaluation (an untrusted simulated
        worker's)."""
        return not self.trust and wid != IN_PROCESS and self.table.kinds.get(wid) == "sim"

    def to_check(
        self, results: list[TrialResult], by: list[str], checked: set[int]
    ) -> list[tuple[int, bool]]:
        """(index, whether to fetch its trajectory) of each result to re-evaluate now.

        Those of :func:`verification_sample` (with the share :meth:`begin` drew) not checked yet,
        and kept results that still lack their trajectory (with ``trust``, only these).
        """
        kept = kept_indices(results, self.spec)
        lacking = {i for i in kept if by[i] != IN_PROCESS and not len(results[i].trajectory)}
        if self.trust:
            return [(i, True) for i in sorted(lacking)]
        sample = verification_sample(results, self.spec, self._drawn, self._on_probation(by))
        return [
            (i, i in kept)
            for i in sorted(sample)
            if self.repeatable(by[i]) and (i not in checked or i in lacking)
        ]

    def _on_probation(self, by: list[str]) -> set[int]:
        """Results of workers on probation: of each, as many as it still lacks confirmations."""
        owed = {wid: self.probation - self.table.confirmed.get(wid, 0) for wid in set(by)}
        chosen = set()
        for i, wid in enumerate(by):
            if self.repeatable(wid) and owed[wid] > 0:
                chosen.add(i)
                owed[wid] -= 1
        return chosen

    def judge(
        self,
        original: tuple[TrialResult, str],
        check: tuple[TrialResult, str],
        in_process: Callable[[], TrialResult],
    ) -> tuple[TrialResult, str, set[str]]:
        """The result to keep, who produced it, and the workers found wrong (now quarantined).

        ``original`` and ``check`` are (result, by) of one candidate. If they agree, both
        workers earn a confirmation (and the one with a trajectory is kept); if not,
        ``in_process()`` decides and whoever disagrees with it is quarantined.
        """
        (result, by), (again, again_by) = original, check
        if same_trial(result, again):
            for wid in (by, again_by):
                self.table.confirm(wid)
            return (again, again_by, set()) if len(again.trajectory) else (result, by, set())
        truth = again if again_by == IN_PROCESS else in_process()
        wrong = set()
        for claimed, wid in (original, check):
            if wid != IN_PROCESS and not same_trial(claimed, truth):
                wrong.add(wid)
                self.table.quarantine(
                    wid,
                    f"its result for a candidate differs from this process's: fitness {claimed.fitness!r} "
                    f"for {truth.fitness!r}, steps {claimed.steps} for {truth.steps}",
                )
        return truth, IN_PROCESS, wrong
