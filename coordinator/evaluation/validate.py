"""Validation on a robot: the run's best rule set re-run on a robot worker beside the run (the reality gap).

With ``[run] validate_on = "robot"``, after generations 0, K, 2K, ... (K =
``validate_every``) and after the run's last, the best rule set so far (the run
directory's best.json) goes to a robot worker through an evaluator of its own,
on a thread of its own. Its trial and the simulator's are appended to the run
directory's validation.jsonl, one JSON record a line (docs/config.md).

Bounds: the generations never wait for a validation. One validation is out at a
time; one that falls due meanwhile waits, and a later one replaces it (the
latest best wins). At the run's end :meth:`Validator.close` waits for what is
still out at most ``wait`` s. A validation never touches the engine, its seeds
or the run's evaluator, so a run's results are those of the same run without
it (docs/model.md, Determinism). A resumed run does not re-validate a generation
already in validation.jsonl: its best rule set is the same (determinism again).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import zenoh

from coordinator.evaluation.dispatch import EvaluationError, ZenohEvaluator
from coordinator.evaluation.evaluate import Interrupted, TrialSpec
from coordinator.results.saved import SavedRuleSet, load_saved
from coordinator.runs.rundir import RunDirectory
from shared.protocol import alive_pattern
from shared.sim import TrialResult


@dataclass(frozen=True)
class _Job:
    generation: int
    best: SavedRuleSet  # best.json after that generation, with its simulated trial


def validation_record(job: _Job, worker: str, result: TrialResult, round_trip: float) -> dict:
    """One line of validation.jsonl: the simulator's trial of the rule set against the robot's."""
    sim = job.best.trial
    return {
        "generation": job.generation,
        "best_generation": job.best.generation,
        "worker": worker,
        "sim_distance": sim.distance,
        "sim_collided": sim.collided,
        "sim_steps": sim.steps,
        "robot_distance": result.distance,
        "robot_collided": result.collided,
        "robot_steps": result.steps,
        "wall_time": result.wall_time,
        "round_trip": round_trip,
        "time": time.time(),
    }


class Validator:
    """Re-runs the best rule set of ``run_dir`` on the workers ``evaluator`` reaches, beside the run."""

    def __init__(
        self, run_dir: RunDirectory, evaluator: ZenohEvaluator, every: int, say: Callable[[str], None]
    ) -> None:
        self.run_dir = run_dir
        self.evaluator = evaluator
        self.every = every
        self.say = say
        self.done = {r.get("generation") for r in run_dir.validations()}
        self.abandoned = False
        self._pending: _Job | None = None
        self._current: _Job | None = None
        self._closing = False
        self._closed = False
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._serve, name="validation", daemon=True)
        self._thread.start()

    def after_generation(self, generation: int, last: bool = False) -> None:
        """Called after each generation is recorded (``last``: the run's final one); never blocks."""
        if (generation % self.every and not last) or generation in self.done:
            return
        self.done.add(generation)
        job = _Job(generation, load_saved(self.run_dir.path))
        with self._cond:
            if self._pending is not None:
                self.say(
                    f"validation: generation {self._pending.generation} skipped (the robot is still on "
                    f"generation {self._current.generation if self._current else '?'})"
                )
            self._pending = job
            self._cond.notify()

    def _serve(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._closing:
                    self._cond.wait()
                if self._pending is None or self.abandoned:
                    return
                self._current, self._pending = self._pending, None
            self._validate(self._current)
            with self._cond:
                self._current = None

    def _validate(self, job: _Job) -> None:
        started = time.monotonic()
        try:
            (result,) = self.evaluator.evaluate(job.best.rules[None], np.array([job.best.trial.seed]))
        except Interrupted:
            return
        except EvaluationError as exc:
            self.say(f"validation of generation {job.generation} failed: {exc}")
            return
        record = validation_record(job, self.evaluator.served_by[0], result, time.monotonic() - started)
        if not all(math.isfinite(v) for v in record.values() if isinstance(v, float)):
            self.say(f"validation of generation {job.generation}: non-finite result from {record['worker']}")
            return
        self.run_dir.append_validation(record)
        self.say(
            f"validation gen {job.generation:>4}  sim D {record['sim_distance']:.3f} m  robot D "
            f"{record['robot_distance']:.3f} m  on {record['worker']} in {record['round_trip']:.1f} s"
        )

    def close(self, wait: float, stop: Callable[[], bool] = lambda: False) -> None:
        """Let the validations still out finish for at most ``wait`` s (or until ``stop()``), then stop.

        Closing again does nothing.
        """
        if self._closed:
            return
        self._closed = True
        with self._cond:
            self._closing = True
            self._cond.notify()
            out = self._out()
        if out and wait > 0 and not stop():
            self.say(f"validation: waiting up to {wait:g} s for {out} (Ctrl-C gives up)")
        deadline = time.monotonic() + wait
        while self._thread.is_alive() and time.monotonic() < deadline and not stop():
            self._thread.join(0.2)
        if self._thread.is_alive():
            with self._cond:
                out = self._out()
                self.abandoned = True
            self.say(f"validation: gave up on {out or 'the validation in flight'} after {wait:g} s")
            self._thread.join(5.0)
        self.evaluator.close()

    def _out(self) -> str:
        """The validations still out, in words ('' if none); called holding the lock."""
        out = [str(j.generation) for j in (self._current, self._pending) if j is not None]
        return f"generation{'s' * (len(out) > 1)} {' and '.join(out)}" if out else ""


def start_validator(
    session: zenoh.Session,
    namespace: str,
    spec: TrialSpec,
    run_dir: RunDirectory,
    kind: str,
    every: int,
    timeout: float | None,
    timeouts: dict[str, float],
    stop: Callable[[], bool],
    say: Callable[[str], None],
    run_id: str,
) -> Validator:
    """A :class:`Validator` on workers of ``kind``, over the run's own session, for run ``run_id``."""
    validator: Validator | None = None

    def prefixed(message: str) -> None:
        say(f"validation: {message}")

    evaluator = ZenohEvaluator(
        session,
        spec,
        namespace,
        kinds=frozenset({kind}),
        timeout=timeout,
        timeouts=timeouts,
        stop=lambda: stop() or (validator is not None and validator.abandoned),
        say=prefixed,
        waiting=f"no {kind} worker alive on {alive_pattern(namespace)}: waiting for one (the run goes on)",
        run_id=run_id,
    )
    validator = Validator(run_dir, evaluator, every, say)
    return validator
