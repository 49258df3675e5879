"""Running an experiment: every (arm, seed) run, many in flight at once on one evaluation pool.

Each run is an ordinary run directory ``DIR/runs/ARM-seedS/`` driven by the very
loop ``animat evolve`` uses (:func:`coordinator.runs.evolve.evolve`), so it is
identical to that command's run in every non-timing field. Up to ``jobs`` runs
go at once, one thread each; a thread spends its time waiting on its workers, so
the generations of the runs in flight interleave and their candidates share the
pool's workers. ``DIR/experiment.json`` holds the resolved arms and each run that
ended (finished or failed); ``--resume`` keeps those, resumes the runs that were
stopped from their checkpoints and starts the rest.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from coordinator.evaluation.evaluate import Evaluator, Interrupted
from coordinator.runs.config import RunConfig
from coordinator.runs.evolve import StopFlag, evolve, open_run
from coordinator.runs.experiment_spec import Arm, ExperimentSpec, run_name
from coordinator.runs.rundir import RunDirectory, atomic_write
from coordinator.runs.session import STOP_REASONS, Quarantine
from shared import zenoh_config

STATE_FILE = "experiment.json"


@dataclass
class Experiment:
    """An experiment directory: its arms (resolved configs), seeds and the runs that ended."""

    path: Path
    name: str
    seeds: tuple[int, ...]
    arms: dict[str, Arm]
    compare: tuple[tuple[str, str], ...]
    ended: dict[str, dict] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @classmethod
    def create(cls, path: str | Path, spec: ExperimentSpec) -> Experiment:
        """A new experiment in ``path``; refuses a directory that already holds one."""
        path = Path(path)
        if (path / STATE_FILE).exists():
            raise ValueError(f"{path} already holds an experiment: resume it with --resume, or choose --out")
        arms = {a.name: Arm(a.name, a.config(0).to_dict(), {}) for a in spec.arms}
        exp = cls(path, spec.name, spec.seeds, arms, spec.compare)
        _lock_directory(path)
        (path / "runs").mkdir(exist_ok=True)
        atomic_write(path / "spec.toml", spec.text.encode())
        exp.save()
        return exp

    @classmethod
    def open(cls, path: str | Path, lock: bool = True) -> Experiment:
        """The experiment in ``path`` (``lock``: hold it for this process, to resume it)."""
        path = Path(path)
        try:
            doc = json.loads((path / STATE_FILE).read_text())
        except FileNotFoundError:
            raise ValueError(f"{path}: not an experiment directory (no {STATE_FILE})") from None
        except json.JSONDecodeError:
            raise ValueError(f"{path / STATE_FILE}: not JSON") from None
        if lock:
            _lock_directory(path)
        arms = {name: Arm(name, config, {}) for name, config in doc["arms"].items()}
        compare = tuple(tuple(p) for p in doc["compare"])
        return cls(path, doc["name"], tuple(doc["seeds"]), arms, compare, doc["runs"])

    def save(self) -> None:
        with self._lock:
            doc = {
                "name": self.name,
                "seeds": list(self.seeds),
                "compare": [list(p) for p in self.compare],
                "arms": {name: arm.config_doc for name, arm in self.arms.items()},
                "runs": self.ended,
            }
            atomic_write(self.path / STATE_FILE, (json.dumps(doc, indent=1) + "\n").encode())

    def end(self, run: str, **how: object) -> None:
        """Record that ``run`` ended: ``state`` finished (with ``reason``) or failed (with ``error``)."""
        with self._lock:
            self.ended[run] = how
        self.save()

    def finished(self, arm: str) -> list[int]:
        """The seeds of arm ``arm`` whose runs finished."""
        return [s for s in self.seeds if self.ended.get(run_name(arm, s), {}).get("state") == "finished"]

    def runs(self) -> list[tuple[Arm, int, str]]:
        """Every (arm, seed, run name), seed by seed, so the first runs in flight cover every arm."""
        return [(arm, seed, run_name(arm.name, seed)) for seed in self.seeds for arm in self.arms.values()]

    def run_dir(self, run: str) -> RunDirectory:
        return RunDirectory(self.path / "runs" / run)


def _lock_directory(path: Path) -> None:
    try:
        RunDirectory(path).lock()
    except ValueError:
        raise ValueError(f"{path} is in use by another animat experiment") from None


@dataclass
class RunEnd:
    """How one run of the experiment ended in this call: finished, failed, stopped or skipped."""

    run: str
    arm: str
    state: str
    detail: str = ""


def budget(arm: Arm) -> int:
    """The most trials a run of ``arm`` can take: its generation limit × trials per generation."""
    config = arm.config(0)
    return config.run.generations * config.engine.trials_per_generation


def run_all(
    exp: Experiment,
    make_evaluator: Callable[[RunConfig, str, Quarantine], Evaluator],
    jobs: int,
    stop: StopFlag,
    on_start: Callable[[str, str, Quarantine], None] = lambda run, arm, quarantine: None,
    on_generation: Callable[[str, dict], None] = lambda run, record: None,
    on_end: Callable[[RunEnd], None] = lambda end: None,
) -> list[RunEnd]:
    """Run every run not yet ended, ``jobs`` at once; a failed run fails its arm (no new runs of it).

    Returns how each run not already ended went. Stops between generations when ``stop`` is set.
    ``make_evaluator(config, run, quarantine)``: the run's evaluator, which gives no work to the
    workers ``quarantine.known()`` names and calls ``quarantine(worker, reason)`` on a new one.
    """
    failed_arms: dict[str, str] = {}  # a run that failed before is tried again
    todo = [job for job in exp.runs() if exp.ended.get(job[2], {}).get("state") != "finished"]

    def one(arm: Arm, seed: int, run: str) -> RunEnd:
        if stop.requested:
            return RunEnd(run, arm.name, "skipped")
        if arm.name in failed_arms:
            end = RunEnd(run, arm.name, "skipped", f"arm {arm.name} failed: {failed_arms[arm.name]}")
            on_end(end)
            return end
        run_dir = exp.run_dir(run)
        evaluator = None
        try:
            if run_dir.started():
                config, engine, totals = open_run(run_dir, None)
            else:
                config, engine, totals = open_run(run_dir, arm.config(seed))
            quarantine = Quarantine(run_dir, lambda: engine.generation)
            on_start(run, arm.name, quarantine)
            evaluator = make_evaluator(config, run, quarantine)
            outcome = evolve(
                run_dir, config, engine, totals, evaluator, stop, lambda r: on_generation(run, r)
            )
        except (Interrupted, zenoh_config.Stopped):
            end = RunEnd(run, arm.name, "stopped")
        except Exception as exc:  # a failed run fails its arm; the other arms go on
            error = str(exc) or type(exc).__name__
            failed_arms.setdefault(arm.name, error)
            exp.end(run, state="failed", error=error)
            end = RunEnd(run, arm.name, "failed", error)
        else:
            if outcome.reason == "stopped":
                end = RunEnd(run, arm.name, "stopped")
            else:
                exp.end(run, state="finished", reason=outcome.reason)
                first = totals["first_adequate"]
                end = RunEnd(
                    run,
                    arm.name,
                    "finished",
                    f"{STOP_REASONS[outcome.reason]} after {outcome.generation} generations, "
                    f"best D {outcome.best_fitness:.3f} m, "
                    + ("no adequate rule set" if first is None else f"first adequate at generation {first}"),
                )
        finally:
            if evaluator is not None:
                evaluator.close()
        on_end(end)
        return end

    with ThreadPoolExecutor(max_workers=max(1, jobs), thread_name_prefix="run") as pool:
        futures = [pool.submit(one, *job) for job in todo]
        while wait(futures, timeout=0.2).not_done:
            pass  # the main thread stays free for the signal handlers
    return [f.result() for f in futures]
