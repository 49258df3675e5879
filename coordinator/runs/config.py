"""A run's configuration: TOML sections -> validated dataclasses, and back to plain data.

Sections (every key optional; the paper's values are the defaults; see docs/config.md):
``[run]`` algorithm, maze, start, generations, seed, until_adequate, target_fitness, evaluate_on,
validate_on, validate_every;
one per engine of :data:`~coordinator.engines.registry.ENGINES` (``[pitt1]``, ``[mich1]``,
``[random]``), its parameters; ``[robot]`` the simulated robot;
``[fuzzy]`` the MF partitions and cut-off; ``[trial]`` max_steps, adequate_fraction, blame_window.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

from coordinator.engines.engine import Engine
from coordinator.engines.operators import check_positive
from coordinator.engines.registry import DEFAULT_ENGINE, ENGINES
from coordinator.evaluation.routing import EVALUATE_ON, VALIDATE_ON
from shared.credit import BLAME_WINDOW
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.sim import ADEQUATE_FRACTION, MAX_STEPS, Robot

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class RunSettings:
    """[run]: what to evolve where, and when to stop."""

    algorithm: str = DEFAULT_ENGINE
    maze: str = "corridor"
    start: str | None = None
    generations: int | None = None
    seed: int = 0
    until_adequate: bool = False
    target_fitness: float | None = None
    evaluate_on: str = "sim"
    validate_on: str | None = None
    validate_every: int = 10

    def __post_init__(self) -> None:
        for name, kinds, what in (
            ("algorithm", str, "a string"),
            ("maze", str, "a built-in maze name or a maze file path"),
            ("start", (str, type(None)), "a start name"),
            ("until_adequate", bool, "true or false"),
        ):
            if not isinstance(getattr(self, name), kinds):
                raise ValueError(f"run.{name} must be {what}, got {getattr(self, name)!r}")
        if self.target_fitness is not None and (
            isinstance(self.target_fitness, bool) or not isinstance(self.target_fitness, (int, float))
        ):
            raise ValueError(f"run.target_fitness must be a number (m), got {self.target_fitness!r}")
        if self.algorithm not in ENGINES:
            raise ValueError(f"run.algorithm must be one of {', '.join(ENGINES)}, got {self.algorithm!r}")
        if self.generations is None:
            object.__setattr__(self, "generations", ENGINES[self.algorithm].generations)
        check_positive("run.generations", self.generations)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"run.seed must be a non-negative integer, got {self.seed!r}")
        if self.evaluate_on not in EVALUATE_ON:
            raise ValueError(
                f"run.evaluate_on must be one of {', '.join(EVALUATE_ON)}, got {self.evaluate_on!r}"
            )
        if self.validate_on is not None and self.validate_on not in VALIDATE_ON:
            raise ValueError(f"run.validate_on must be {' or '.join(VALIDATE_ON)}, got {self.validate_on!r}")
        if self.validate_on is not None and self.evaluate_on != "sim":
            raise ValueError(
                f"run.validate_on compares simulated with {self.validate_on} trials: it needs "
                f"run.evaluate_on = sim, not {self.evaluate_on}"
            )
        check_positive("run.validate_every", self.validate_every)


@dataclass(frozen=True)
class TrialSettings:
    """[trial]: max_steps per trial (steps of robot.dt s; 2000 = 200 s); adequate_fraction of the
    maze diagonal that an adequate trial's D must reach; blame_window, steps before a collision
    whose taking-part rules are blamed (Mich1 credit)."""

    max_steps: int = MAX_STEPS
    adequate_fraction: float = ADEQUATE_FRACTION
    blame_window: int = BLAME_WINDOW

    def __post_init__(self) -> None:
        check_positive("trial.max_steps", self.max_steps)
        if (
            isinstance(self.blame_window, bool)
            or not isinstance(self.blame_window, int)
            or self.blame_window < 0
        ):
            raise ValueError(f"trial.blame_window must be an integer >= 0 (steps), got {self.blame_window!r}")
        if not 0.0 <= self.adequate_fraction <= 1.0:
            raise ValueError(f"trial.adequate_fraction must lie in [0, 1], got {self.adequate_fraction}")


@dataclass(frozen=True)
class RunConfig:
    """Everything a run needs, resolved: the maze is carried whole, not by name."""

    run: RunSettings = field(default_factory=RunSettings)
    engine: object = field(default_factory=ENGINES[DEFAULT_ENGINE].config_class)
    """The engine's config: an instance of ``ENGINES[run.algorithm].config_class``."""
    robot: Robot = field(default_factory=Robot)
    fuzzy: FuzzySystem = field(default_factory=FuzzySystem)
    trial: TrialSettings = field(default_factory=TrialSettings)
    maze: Maze = field(default_factory=lambda: Maze.builtin("corridor"))

    def make_engine(self) -> Engine:
        return ENGINES[self.run.algorithm](self.engine, seed=self.run.seed)

    def to_dict(self) -> dict:
        """Plain data (JSON/TOML-able) that :func:`from_dict` reads back to an equal config."""
        return {
            "run": asdict(self.run),
            self.run.algorithm: asdict(self.engine),
            "robot": asdict(self.robot),
            "fuzzy": asdict(self.fuzzy),
            "trial": asdict(self.trial),
            "maze": self.maze.to_dict(),
        }


def _section(cls: type, doc: dict, name: str):
    values = doc.get(name, {})
    if not isinstance(values, dict):
        raise ValueError(f"[{name}] must be a table of keys")
    known = {f.name for f in dataclasses.fields(cls)}
    for key in values:
        if key not in known:
            raise ValueError(f"unknown key {name}.{key} (known: {', '.join(sorted(known))})")
    try:
        return cls(**values)
    except TypeError as exc:
        raise ValueError(f"[{name}]: {exc}") from None


def from_dict(doc: dict, overrides: dict | None = None) -> RunConfig:
    """Validate a config document (the TOML structure); ``overrides`` replace [run] keys."""
    known_sections = {"run", *ENGINES, "robot", "fuzzy", "trial", "maze"}
    for key in doc:
        if key not in known_sections:
            raise ValueError(f"unknown section [{key}] (known: {', '.join(sorted(known_sections))})")
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    if not isinstance(doc.get("run", {}), dict):
        raise ValueError("[run] must be a table of keys")
    run = _section(RunSettings, {"run": {**doc.get("run", {}), **given}}, "run")
    for name, engine_cls in ENGINES.items():
        if name in doc:
            _section(engine_cls.config_class, doc, name)  # a section for another engine is checked too
    engine_config = ENGINES[run.algorithm].config_class
    if isinstance(doc.get("maze"), dict) and "maze" not in given:
        maze = Maze.from_dict(doc["maze"], where="config maze")  # a run directory's resolved maze
    else:
        maze = Maze.resolve(run.maze)
    maze.start_pose(run.start)
    config = RunConfig(
        run=run,
        engine=_section(engine_config, doc, run.algorithm),
        robot=_section(Robot, doc, "robot"),
        fuzzy=_section(FuzzySystem, doc, "fuzzy"),
        trial=_section(TrialSettings, doc, "trial"),
        maze=maze,
    )
    fuzzy, engine = config.fuzzy, config.engine
    if (engine.n_input_mfs, engine.n_output_mfs) != (fuzzy.n_input_mfs, fuzzy.n_output_mfs):
        raise ValueError(
            f"{run.algorithm}.n_input_mfs/n_output_mfs ({engine.n_input_mfs}/{engine.n_output_mfs}) "
            f"must match the fuzzy MF counts ({fuzzy.n_input_mfs}/{fuzzy.n_output_mfs})"
        )
    return config


def with_credit(config: RunConfig, credit: str) -> RunConfig:
    """``config`` with Mich1's credit assignment replaced (the ``--credit`` flag)."""
    if config.run.algorithm != "mich1":
        raise ValueError(f"--credit applies to mich1 only, not {config.run.algorithm}")
    return dataclasses.replace(config, engine=dataclasses.replace(config.engine, credit=credit))


def load(path: str | Path | None, overrides: dict | None = None) -> RunConfig:
    """Read a TOML config file (None: all defaults) and apply [run] overrides."""
    doc: dict = {}
    if path is not None:
        path = Path(path)
        try:
            doc = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ValueError(f"{path}: no such config file") from None
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML ({exc})") from None
        try:
            return from_dict(doc, overrides)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None
    return from_dict(doc, overrides)
