"""Running the real ``animat`` command in subprocesses."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from shared.maze import Maze
from shared.rules import FIELDS

CIRCLING = np.column_stack([np.array(list(itertools.product((1, 2, 3), repeat=5))), np.full(3**5, 13)])
"""A rule set (243 rules: every antecedent, a hard turn) that circles and never collides in OPEN_MAZE."""
OPEN_MAZE = Maze(size=(10.0, 10.0), starts={"c": (5.0, 5.0, 0.0)})
"""An empty 10 m × 10 m maze, started in its middle."""

FITNESS_COLUMNS = (
    "generation",
    "evaluations",
    "best",
    "mean",
    "median",
    "worst",
    "best_distance",
    "collided",
)


# A short Pitt1 run on warehouse/open, shared by the multi-worker tests.
PITT1 = [
    "--algorithm",
    "pitt1",
    "--maze",
    "warehouse",
    "--start",
    "open",
    "--seed",
    "11",
    "--generations",
    "4",
]


def write_rule_set(path: str | Path, rules) -> None:
    """A rule set file as ``animat replay`` reads it: ``{"fields": [...], "rules": [[...], ...]}``."""
    doc = {"fields": list(FIELDS), "rules": np.asarray(rules).tolist()}
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")


def animat(*args: str, check: bool = True, timeout: float = 300) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, "-m", "coordinator.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if check:
        assert proc.returncode == 0, f"animat {' '.join(map(str, args))} failed:\n{proc.stderr}"
    return proc


def spawn(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "coordinator.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **kwargs.pop("env", {})},
        **kwargs,
    )


def rest_of_output(proc: subprocess.Popen, timeout: float) -> tuple[str, str]:
    """Wait for ``proc``, then read the rest of its stdout and stderr through the same readers.

    ``communicate()`` reads the raw pipes and so skips lines an earlier ``readline()``
    had already buffered; the output must fit the pipe buffers (64 KiB).
    """
    proc.wait(timeout=timeout)
    return proc.stdout.read(), proc.stderr.read()


def fitness_columns(run_dir: str | Path) -> list[tuple]:
    """The generations.jsonl columns that must be identical between equivalent runs."""
    lines = (Path(run_dir) / "generations.jsonl").read_text().splitlines()
    return [tuple(json.loads(line)[k] for k in FITNESS_COLUMNS) for line in lines]
