"""Per-generation progress: a rich live line on stderr, or JSON records on stdout; --quiet: no notices."""

from __future__ import annotations

import json
import sys

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class GenerationProgress:
    """Reports each generation's record; use as a context manager around the run."""

    def __init__(self, total: int, done: int, quiet: bool = False, as_json: bool = False) -> None:
        self.as_json = as_json
        self.console = Console(stderr=True, quiet=quiet, soft_wrap=True)  # piped: whole lines, no wrap at 80
        self.bar = Progress(
            TextColumn("[bold]gen {task.completed:>4.0f}/{task.total:.0f}"),
            BarColumn(),
            TextColumn("{task.description}"),
            TimeElapsedColumn(),
            TextColumn("left"),
            TimeRemainingColumn(),
            console=self.console,
            transient=True,
            disable=not self.console.is_terminal,  # piped: only the lines, no bar
        )
        self.task = self.bar.add_task("", total=total, completed=done)

    def __enter__(self) -> GenerationProgress:
        self.bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.bar.__exit__(*exc)

    def __call__(self, record: dict) -> None:
        rate = record["evaluations_in_generation"] / max(record["wall_time"], 1e-9)
        line = (
            f"gen {record['generation']:>4}  best {record['best']:7.3f}  mean {record['mean']:7.3f}  "
            f"collided {record['collided']:>3}  {rate:8.1f} evals/s"
            + ("  adequate" if record["adequate"] else "")
        )
        if self.as_json:
            print(json.dumps(record, allow_nan=False), flush=True)
        else:
            self.console.print(line, highlight=False)
        self.bar.update(self.task, advance=1, description=f"best {record['best']:.3f}  {rate:.0f} evals/s")

    def say(self, message: str) -> None:
        """A line for the user (on stderr, suppressed by --quiet)."""
        self.console.print(message, highlight=False, markup=False)

    def warn(self, message: str) -> None:
        """A line the user must see even with --quiet (e.g. a quarantined worker), on stderr."""
        if self.console.quiet:
            print(f"animat: {message}", file=sys.stderr, flush=True)
        else:
            self.say(message)
