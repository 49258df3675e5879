"""What ``animat evolve`` and every run of ``animat experiment`` share around the generation loop.

The signals that stop a run, the description its publisher gives monitors, why it
stopped, and its quarantine (``quarantine.jsonl``, kept across resumes).
"""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from coordinator.runs.config import RunConfig
from coordinator.runs.evolve import StopFlag
from coordinator.runs.rundir import RunDirectory

STOP_REASONS = {
    "generations": "generation limit",
    "adequate": "adequate rule set",
    "target": "target fitness",
}
"""An :class:`~coordinator.runs.evolve.Outcome` reason (but ``stopped``) in words."""


@contextmanager
def stop_on_signals(stop: StopFlag) -> Iterator[StopFlag]:
    """Within the block SIGINT and SIGTERM set ``stop`` (the run stops between generations) instead
    of raising; the previous handlers come back after it."""

    def on_signal(signum: int, _frame: object) -> None:
        stop.signal = signum

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def about(config: RunConfig) -> dict:
    """What a run's publisher says of it to monitors (docs/protocol.md §8)."""
    return {
        "algorithm": config.run.algorithm,
        "maze": config.maze.name,
        "start": config.run.start or config.maze.default_start,
        "generations": config.run.generations,
    }


class Quarantine:
    """A run's quarantined workers: those its directory records (a resumed run keeps distrusting
    them) and each new one, appended to ``quarantine.jsonl`` with the generation it happened in and
    told to the run's publisher, if it has one."""

    def __init__(self, run_dir: RunDirectory, generation: Callable[[], int]) -> None:
        self.run_dir = run_dir
        self.generation = generation
        self.publisher = None

    def known(self) -> dict[str, str]:
        """The workers quarantined so far in the run: id -> reason."""
        return self.run_dir.quarantined()

    def __call__(self, worker: str, reason: str) -> None:
        self.run_dir.append_quarantine(worker, reason, self.generation())
        if self.publisher is not None:
            self.publisher.quarantined[worker] = reason

    def publish_to(self, publisher) -> None:
        """Tell ``publisher`` (a RunPublisher) the quarantined workers, now and as they come."""
        publisher.quarantined.update(self.known())
        self.publisher = publisher
