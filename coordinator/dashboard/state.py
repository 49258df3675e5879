"""What the dashboard knows, as plain objects: runs, workers, robot trials and experiments.

:class:`Board` takes news from any thread (zenoh's callbacks, the directory poller) and counts
changes in ``version``, so a page redraws only when something changed; :meth:`Board.snapshot`
hands a page deep copies to draw. Reading run and experiment directories is here too
(:func:`read_run_directory`, :func:`read_experiment`): no network, no browser.
"""

from __future__ import annotations

import json
import math
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from coordinator.evaluation.routing import worker_activity
from coordinator.results.export import rule_words
from coordinator.results.saved import load_saved
from coordinator.runs import config as run_config
from coordinator.runs.experiment import STATE_FILE, Experiment
from coordinator.runs.experiment_spec import run_name
from coordinator.runs.rundir import RunDirectory
from shared.maze import Maze
from shared.protocol import run_id_for

PATH_POINTS = 20_000
"""Most points of a robot's live path kept (the oldest go first)."""

RESET_JUMP = 0.3
"""m: a robot whose odometry jumps farther than this between two readings, or back to its odometry
frame's origin exactly (a reset stand-in robot's), was reset: a new path begins."""


@dataclass
class BestTrial:
    """A run's best rule set: its trial's path on the maze and its active rules in words."""

    x: list[float]
    """m, the start first, then the pose after each step"""
    y: list[float]
    distance: float
    """D (m)"""
    collided: bool
    rules: list[tuple[float, str]]
    """(activity: summed firing strength over the trial, rule in words), most active first; active only"""


@dataclass
class RunView:
    """One run, from its publications on zenoh, its directory, or both."""

    run: str
    """the run id (its directory's name made a key chunk)"""
    algorithm: str = "?"
    maze: str = "?"
    start: str = "?"
    seed: int | None = None
    credit: str = ""
    limit: int | None = None
    """generation limit"""
    state: str = "running"
    """running | finished | stopped | failed | gone (its coordinator left) | saved (a directory)"""
    records: dict[int, dict] = field(default_factory=dict)
    quarantined: dict[str, str] = field(default_factory=dict)
    """worker -> reason"""
    directory: str | None = None
    maze_map: Maze | None = None
    best: BestTrial | None = None
    best_version: int = 0
    """bumped whenever ``best`` is replaced"""
    validations: list[dict] = field(default_factory=list)
    """{"generation", "sim_distance", "robot_distance" (m), ...} as validation.jsonl"""

    generation: int | None = None
    """the last generation recorded"""
    best_distance: float | None = None
    """the best D (m) of any generation so far"""
    adequate: int | None = None
    """the first generation with an adequate rule set"""

    def add(self, record: dict) -> None:
        """Keep a generation record (as generations.jsonl's); the figures above follow it."""
        g = int(record["generation"])
        self.records[g] = record
        self.generation = g if self.generation is None else max(self.generation, g)
        d = record.get("best_distance")
        if isinstance(d, (int, float)):
            self.best_distance = d if self.best_distance is None else max(self.best_distance, d)
        if record.get("adequate") and (self.adequate is None or g < self.adequate):
            self.adequate = g

    @property
    def label(self) -> str:
        return f"{self.algorithm} {self.maze}/{self.start} seed {'?' if self.seed is None else self.seed}"


@dataclass
class WorkerView:
    """One worker as its info reply says (docs/protocol.md §6); ``gone`` once it left the pool."""

    worker_id: str
    kind: str
    host: str
    capacity: int
    served: int | None
    busy: bool | None
    errors: int | None
    now: str
    """what it does now: busy / idle, or a robot's state and trial step"""
    quarantined: dict[str, str]
    """run -> reason"""
    robot: str | None = None
    arena: str = ""
    gone: bool = False

    @classmethod
    def from_info(cls, info: dict) -> WorkerView:
        """From one entry of ``coordinator.evaluation.launch.list_workers``."""
        return cls(
            worker_id=str(info["worker_id"]),
            kind=str(info.get("kind", "?")),
            host=str(info.get("host", "?")),
            capacity=int(info.get("capacity", 0)),
            served=info.get("evaluations"),
            busy=info.get("busy"),
            errors=info.get("errors"),
            now=worker_activity(info),
            quarantined=dict(info.get("quarantined", {})),
            robot=info.get("robot"),
            arena=str(info.get("arena", "") or ""),
        )


@dataclass
class RobotView:
    """A robot's live trial: its path so far on the maze and its five latest range readings."""

    robot: str
    maze: Maze | None = None
    """the maze of its worker's arena, if it is a built-in one (the path is drawn from its start)"""
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """the maze's start pose (x m, y m, heading rad) the odometry frame stands on"""
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    ranges: list[float] = field(default_factory=list)
    """m: front, left45, left90, right45, right90"""

    def add_pose(self, ox: float, oy: float) -> bool:
        """A pose in the odometry frame (m), placed on the maze at the start pose; whether the path
        changed (a robot standing still repeats its pose)."""
        x0, y0, h0 = self.start
        x, y = x0 + math.cos(h0) * ox - math.sin(h0) * oy, y0 + math.sin(h0) * ox + math.cos(h0) * oy
        if self.x and (x, y) == (self.x[-1], self.y[-1]):
            return False
        if ox == oy == 0.0 or (self.x and math.hypot(x - self.x[-1], y - self.y[-1]) > RESET_JUMP):
            self.x, self.y = [], []
        self.x.append(x)
        self.y.append(y)
        if len(self.x) > PATH_POINTS:
            del self.x[: len(self.x) - PATH_POINTS], self.y[: len(self.y) - PATH_POINTS]
        return True


@dataclass
class ExperimentView:
    """An experiment directory: an arms × seeds grid of run states and its report, once written."""

    path: str
    name: str
    seeds: list[int]
    arms: list[str]
    states: dict[tuple[str, int], str]
    """(arm, seed) -> waiting | started | running | finished | failed"""
    report: str = ""
    """report.md's text ("" before it is written)"""
    figures: dict[str, bytes] = field(default_factory=dict)
    """file name -> PNG bytes of the report's figures"""

    @property
    def runs(self) -> list[str]:
        return [run_name(arm, seed) for arm in self.arms for seed in self.seeds]


@dataclass
class Snapshot:
    """Copies of a :class:`Board`'s contents at one ``version``, for drawing."""

    version: int
    runs: list[RunView]
    workers: list[WorkerView]
    robots: list[RobotView]
    experiments: list[ExperimentView]
    network: str
    """where the dashboard listens: the zenoh endpoints, or "no network\""""


class Board:
    """Everything the dashboard shows, safe to update from any thread."""

    def __init__(self, network: str = "no network") -> None:
        self._lock = threading.Lock()
        self.version = 0
        self.network = network
        self.runs: dict[str, RunView] = {}
        self.workers: dict[str, WorkerView] = {}
        self.robots: dict[str, RobotView] = {}
        self.experiments: dict[str, ExperimentView] = {}
        self._snapshot: Snapshot | None = None

    def _changed(self) -> None:
        self.version += 1

    def _run(self, run: str) -> RunView:
        return self.runs.setdefault(run, RunView(run))

    def take_record(self, run: str, record: dict) -> None:
        """A generation record (as generations.jsonl's) of ``run``."""
        with self._lock:
            self._run(run).add(record)
            self._changed()

    def take_status(self, doc: dict) -> None:
        """A run's status or history reply (docs/protocol.md §8): what it is, its state, its records."""
        with self._lock:
            view = self._run(doc["run"])
            view.algorithm = str(doc.get("algorithm", view.algorithm))
            view.maze = str(doc.get("maze", view.maze))
            view.start = str(doc.get("start", view.start))
            if isinstance(doc.get("generations"), int):
                view.limit = doc["generations"]
            if isinstance(doc.get("state"), str):
                view.state = doc["state"]
            if isinstance(doc.get("quarantined"), dict):
                view.quarantined = {str(k): str(v) for k, v in doc["quarantined"].items()}
            records = doc.get("records")
            for r in records if isinstance(records, list) else []:
                if isinstance(r, dict) and isinstance(r.get("generation"), int):
                    view.add(r)
            self._changed()

    def take_gone(self, run: str) -> None:
        """The run's coordinator left; unless it said how it ended, the run is gone."""
        with self._lock:
            view = self._run(run)
            if view.state == "running":
                view.state = "gone"
                self._changed()

    def take_directory(self, view: RunView, records: list[dict], best: BestTrial | None) -> None:
        """What a run directory holds: its settings, new records, and its best trial if it changed."""
        with self._lock:
            known = self._run(view.run)
            for name in ("algorithm", "maze", "start", "seed", "credit", "directory", "maze_map"):
                setattr(known, name, getattr(view, name))
            known.limit = max(known.limit or 0, view.limit or 0) or None  # a resume may raise config.json's
            known.validations = view.validations
            if known.state in ("running", "saved") or view.state == "running":  # an end heard on zenoh stays
                known.state = view.state
            for r in records:
                known.add(r)
            if best is not None:
                known.best, known.best_version = best, known.best_version + 1
            self._changed()

    def take_workers(self, infos: list[dict]) -> None:
        """The workers alive now; a worker seen before and missing now is kept, marked gone."""
        with self._lock:
            before = {k: replace(v) for k, v in self.workers.items()}
            alive = {str(w["worker_id"]) for w in infos}
            for info in infos:
                self.workers[str(info["worker_id"])] = WorkerView.from_info(info)
            for worker_id, view in self.workers.items():
                view.gone = worker_id not in alive
            if self.workers != before:  # a quiet pool redraws no page
                self._changed()

    def robot(self, name: str, maze: Maze | None, start: str | None = None) -> None:
        """Start following robot ``name`` standing in ``maze`` at ``start`` (None: the maze's first;
        an unknown maze: the odometry frame as it is)."""
        with self._lock:
            pose = maze.start_pose(start) if maze is not None else (0.0, 0.0, 0.0)
            self.robots.setdefault(name, RobotView(name, maze, tuple(float(v) for v in pose)))
            self._changed()

    def take_pose(self, robot: str, ox: float, oy: float) -> None:
        """An odometry position (m, in the robot's odometry frame)."""
        with self._lock:
            if self.robots[robot].add_pose(ox, oy):
                self._changed()

    def take_ranges(self, robot: str, ranges: list[float]) -> None:
        """The five range readings (m) of the robot's latest scan."""
        with self._lock:
            view, ranges = self.robots[robot], [float(r) for r in ranges]
            if ranges != view.ranges:
                view.ranges = ranges
                self._changed()

    def take_experiment(self, view: ExperimentView) -> None:
        with self._lock:
            self.experiments[view.path] = view
            self._changed()

    def snapshot(self) -> Snapshot:
        """Copies of everything now; pages at one version share one (they only read it). Records,
        best trials, validations and experiments are never changed once taken, so they are shared."""
        with self._lock:
            if self._snapshot is not None and self._snapshot.version == self.version:
                return self._snapshot
            self._snapshot = Snapshot(
                self.version,
                [
                    replace(r, records=dict(r.records), quarantined=dict(r.quarantined))
                    for r in sorted(self.runs.values(), key=lambda r: r.run)
                ],
                [replace(w) for w in sorted(self.workers.values(), key=lambda w: w.worker_id)],
                [
                    replace(r, x=list(r.x), y=list(r.y), ranges=list(r.ranges))
                    for r in sorted(self.robots.values(), key=lambda r: r.robot)
                ],
                list(self.experiments.values()),
                self.network,
            )
            return self._snapshot


# -- directories ---------------------------------------------------------------------------------


def directory_kind(path: str | Path) -> str:
    """``run`` or ``experiment``; a ValueError naming ``path`` for anything else."""
    path = Path(path)
    if (path / "config.json").is_file():
        return "run"
    if (path / STATE_FILE).is_file():
        return "experiment"
    raise ValueError(f"{path}: not a run directory (no config.json) nor an experiment (no {STATE_FILE})")


def read_run_directory(path: str | Path) -> RunView:
    """A run directory's settings, state and validations (its records: :class:`RecordTail`)."""
    run_dir = RunDirectory(path)
    config = run_config.from_dict(run_dir.config())
    s = config.run
    done = run_dir.generations_path.exists() and _finished(run_dir, s.generations)
    state = "running" if run_dir.endpoint_path.exists() else ("finished" if done else "saved")
    return RunView(
        run=run_id_for(run_dir.path.name),
        algorithm=s.algorithm,
        maze=config.maze.name,
        start=s.start or config.maze.default_start,
        seed=s.seed,
        credit=str(getattr(config.engine, "credit", "") or ""),
        limit=s.generations,
        state=state,
        directory=str(run_dir.path),
        maze_map=config.maze,
        validations=run_dir.validations() if run_dir.validation_path.exists() else [],
    )


def _finished(run_dir: RunDirectory, limit: int) -> bool:
    """Whether the run recorded its last generation (a run stopped early by a target is 'saved')."""
    records = run_dir.records()
    return bool(records) and records[-1]["generation"] >= limit - 1


def read_best(path: str | Path) -> BestTrial | None:
    """A run directory's best rule set and its trial (None before the first generation ends)."""
    try:
        saved = load_saved(path)
    except (ValueError, FileNotFoundError, json.JSONDecodeError):
        return None  # not written yet, or being replaced
    c, trial = saved.config, saved.trial
    if c is None or trial is None:
        return None
    start = c.maze.start_pose(c.run.start)
    points = np.vstack([[start], trial.trajectory.astype(float)])
    order = np.argsort(-trial.activity, kind="stable")
    rules = [
        (float(trial.activity[r]), rule_words(saved.rules[r], c.fuzzy))
        for r in order
        if trial.activity[r] > 0
    ]
    return BestTrial(points[:, 0].tolist(), points[:, 1].tolist(), trial.distance, trial.collided, rules)


class RecordTail:
    """The new lines of a run's generations.jsonl since the last call (a resume may rewrite it)."""

    def __init__(self, path: str | Path) -> None:
        self.path = RunDirectory(path).generations_path
        self.offset = 0

    def read(self) -> list[dict]:
        try:
            with open(self.path, "rb") as f:
                if f.seek(0, 2) < self.offset:  # rewritten shorter: read it again
                    self.offset = 0
                f.seek(self.offset)
                data = f.read()
        except FileNotFoundError:
            return []
        whole = data[: data.rfind(b"\n") + 1]  # a line still being written waits
        self.offset += len(whole)
        return [json.loads(line) for line in whole.splitlines() if line.strip()]


def read_experiment(path: str | Path) -> ExperimentView:
    """An experiment directory's grid of run states and its report (if written)."""
    exp = Experiment.open(path, lock=False)
    states = {}
    for arm, seed, run in exp.runs():
        ended = exp.ended.get(run, {}).get("state")
        run_dir = exp.run_dir(run)
        if ended:
            states[arm.name, seed] = str(ended)
        elif run_dir.endpoint_path.exists():
            states[arm.name, seed] = "running"
        elif (run_dir.path / "config.json").exists():
            states[arm.name, seed] = "started"  # running in-process, or stopped: no lock is probed
        else:
            states[arm.name, seed] = "waiting"
    report = exp.path / "report.md"
    return ExperimentView(
        path=str(exp.path),
        name=exp.name,
        seeds=list(exp.seeds),
        arms=list(exp.arms),
        states=states,
        report=report.read_text() if report.exists() else "",
        figures={p.name: p.read_bytes() for p in sorted(exp.path.glob("*.png"))},
    )
