"""An experiment's progress: one rich bar (runs done, trials/s, ETA) and a line of counts per arm.

The bar's unit is the trial: its total is every run's trial budget (generation
limit × trials a generation); a run that stops early (adequate, target) gives
up the rest of its budget, so the ETA shrinks. Updates come from the run
threads; rich's Live redraws from its own thread.
"""

from __future__ import annotations

import threading
import time
from collections import Counter

from rich.console import Console, Group
from rich.live import Live
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.text import Text

from coordinator.runs.experiment import RunEnd


class ExperimentProgress:
    """Context manager around :func:`coordinator.runs.experiment.run_all`; its methods are the hooks."""

    def __init__(
        self, arms: dict[str, int], budgets: dict[str, int], done: dict[str, int], quiet: bool = False
    ) -> None:
        """``arms``: runs per arm; ``budgets``: trials per run of each arm; ``done``: runs already ended."""
        self.console = Console(stderr=True, quiet=quiet, soft_wrap=True)  # piped: whole lines
        self.arms = arms
        self.budgets = budgets
        self.counts = {arm: Counter(finished=done.get(arm, 0)) for arm in arms}
        self.running: dict[str, set[str]] = {arm: set() for arm in arms}
        self.trials: dict[str, int] = {}
        self.runs = sum(arms.values())
        self._lock = threading.Lock()
        self.trials_now = 0
        self._started = time.monotonic()
        self.bar = Progress(
            TextColumn("[bold]runs {task.fields[runs]}"),
            BarColumn(),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            TextColumn("left"),
            TimeRemainingColumn(),
            console=self.console,
        )
        total = sum(arms[a] * budgets[a] for a in arms)
        finished = sum(done.get(a, 0) * budgets[a] for a in arms)
        self.task = self.bar.add_task("", total=total, completed=finished, runs=self._runs_text(), rate="")
        self.live = Live(self, console=self.console, transient=True, refresh_per_second=4)

    def _runs_text(self) -> str:
        ended = sum(c["finished"] + c["failed"] + c["skipped"] for c in self.counts.values())
        return f"{ended}/{self.runs}"

    def __rich__(self) -> Group:
        lines = []
        width = max(map(len, self.arms))
        for arm, n in self.arms.items():
            c = self.counts[arm]
            line = f"  {arm:<{width}}  {c['finished']:>3}/{n} done  {c['running']:>2} running"
            if c["failed"] or c["skipped"]:
                line += f"  {c['failed']} failed, {c['skipped']} skipped"
            lines.append(line)
        return Group(self.bar, Text("\n".join(lines)))

    def __enter__(self) -> ExperimentProgress:
        self.live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.live.__exit__(*exc)

    def say(self, message: str) -> None:
        self.console.print(message, highlight=False, markup=False, soft_wrap=True)

    def start(self, run: str, arm: str) -> None:
        with self._lock:
            self.running[arm].add(run)

    def generation(self, run: str, record: dict) -> None:
        with self._lock:
            n = record["evaluations_in_generation"]
            self.trials[run] = record["evaluations"]
            self.trials_now += n
            rate = self.trials_now / max(time.monotonic() - self._started, 1e-9)
            self.bar.update(self.task, advance=n, rate=f"{rate:,.0f} trials/s")

    def end(self, end: RunEnd) -> None:
        with self._lock:
            c = self.counts[end.arm]
            self.running[end.arm].discard(end.run)
            if end.state in ("finished", "failed", "skipped"):
                c[end.state] += 1
                left = self.budgets[end.arm] - self.trials.get(end.run, 0)
                self.bar.update(self.task, advance=max(0, left), runs=self._runs_text())
        if end.state == "finished":
            self.say(f"{end.run}: {end.detail}")
        elif end.state == "failed":
            self.say(f"{end.run} failed: {end.detail}")
