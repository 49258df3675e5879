"""Reading what runs left behind: rule sets, their trials, and the settings they ran with."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coordinator.runs import config as run_config
from coordinator.runs.config import RunConfig
from coordinator.runs.rundir import RunDirectory
from shared.fuzzy import FuzzyController, FuzzySystem
from shared.maze import Maze
from shared.rules import load_rule_set
from shared.sim import TrialResult


@dataclass
class SavedRuleSet:
    """A rule set from a run (or a bare file), with its recorded trial when there is one."""

    rules: np.ndarray
    label: str
    """Where it came from: the file's path."""
    config: RunConfig | None
    generation: int | None = None
    trial: TrialResult | None = None
    name: str = ""
    """For a figure's title: the file's name, after its run directory's name if it is in one."""


def _run_config(run: Path) -> RunConfig | None:
    return run_config.from_dict(RunDirectory(run).config()) if (run / "config.json").exists() else None


def load_saved(source: str | Path, generation: str = "best") -> SavedRuleSet:
    """A run directory (its ``best`` or generation ``G``), or a rule set JSON file.

    A file inside a run directory (``best.json``, ``generations/0007.json``) brings the run's settings.
    """
    source = Path(source)
    if source.is_dir():
        if generation == "best":
            path = source / "best.json"
        elif generation.isdigit():
            path = source / "generations" / f"{int(generation):04d}.json"
        else:
            raise ValueError(f"--generation must be 'best' or a generation number, got {generation!r}")
        if not path.exists():
            raise ValueError(f"{source}: no rule set for generation {generation} ({path.name} is missing)")
        run = source
    else:
        path = source
        run = source.parent.parent if source.parent.name == "generations" else source.parent
    config = _run_config(run)
    fuzzy = config.fuzzy if config is not None else FuzzySystem()
    rules = load_rule_set(path, fuzzy.n_input_mfs, fuzzy.n_output_mfs)
    doc = json.loads(path.read_text())
    trial = None
    if isinstance(doc, dict) and "trial" in doc:
        t = doc["trial"]
        trajectory = (
            path.with_suffix(".npy") if path.name != "best.json" else path.parent / "best_trajectory.npy"
        )
        try:
            trial = TrialResult(
                distance=float(t["distance"]),
                fitness=float(t["fitness"]),
                collided=bool(t["collided"]),
                steps=int(t["steps"]),
                activity=np.array(t["activity"], dtype=float),
                trajectory=np.load(trajectory) if trajectory.exists() else np.zeros((0, 3), np.float32),
                seed=int(t["seed"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: malformed 'trial' ({type(exc).__name__}: {exc})") from None
    gen = doc.get("generation") if isinstance(doc, dict) else None
    whole, run_whole = path.resolve(), run.resolve()
    name = f"{run_whole.name}/{whole.relative_to(run_whole)}" if config is not None else path.name
    return SavedRuleSet(rules, str(path), config, gen, trial, name)


def step_strengths(
    controller: FuzzyController, maze: Maze, start: str | None, trajectory: np.ndarray, robot
) -> np.ndarray:
    """Firing strengths (steps, R) at each step of a recorded trajectory (noise-free sensing)."""
    poses = np.vstack([[maze.start_pose(start)], trajectory[:-1].astype(float)])
    ranges = maze.sense(poses[:, 0], poses[:, 1], poses[:, 2], robot.sensor_angles, robot.max_range)
    strengths = controller.strengths(ranges)
    return np.where(strengths >= controller.system.cutoff, strengths, 0.0)
