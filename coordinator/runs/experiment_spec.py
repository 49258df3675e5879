"""An experiment spec (TOML): arms, each an ``animat evolve`` setting, run on every seed.

::

    name = "mine"            # optional; names the default output directory
    seeds = [1, 2, 3]        # or: seeds = 20, meaning 1..20
    compare = [["a", "b"]]   # optional: the arm pairs the report tests (default: arms on one maze/start)
    [[arm]]
    name = "pitt1-corridor"  # [a-z0-9-]+, unique
    algorithm = "pitt1"
    maze = "corridor"        # a built-in name or a maze file
    start = "left"           # optional, likewise generations, until_adequate, target_fitness
    [arm.config]             # optional: any section of an evolve --config TOML
    pitt1 = { population = 10 }

The run of arm A with seed S has the config ``animat evolve --config C --algorithm ...
--seed S`` would have, C being ``[arm.config]``. The built-in specs ``paper`` and
``paper-params`` are files in ``experiment_specs/``.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

from coordinator.runs import config as run_config
from coordinator.runs.config import RunConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

BUILTIN_DIR = Path(__file__).with_name("experiment_specs")
BUILTINS = ("paper", "paper-params")
SPEC_KEYS = ("name", "seeds", "compare", "arm")
ARM_KEYS = ("name", "algorithm", "maze", "start", "generations", "until_adequate", "target_fitness", "config")
_NAME = re.compile(r"[a-z0-9-]+")


@dataclass(frozen=True)
class Arm:
    """One setting of the experiment: ``overrides`` are the [run] keys the arm gives."""

    name: str
    config_doc: dict
    overrides: dict

    def config(self, seed: int) -> RunConfig:
        """The resolved config of this arm's run with ``seed`` (as ``animat evolve`` builds it)."""
        return run_config.from_dict(self.config_doc, {**self.overrides, "seed": seed})


@dataclass(frozen=True)
class ExperimentSpec:
    name: str
    seeds: tuple[int, ...]
    arms: tuple[Arm, ...]
    compare: tuple[tuple[str, str], ...]
    text: str
    """The spec's TOML text, kept in the experiment directory so that --resume reads the same spec."""

    def arm(self, name: str) -> Arm:
        return next(a for a in self.arms if a.name == name)

    def runs(self) -> list[tuple[Arm, int]]:
        """Every (arm, seed), seed by seed, so the first runs in flight cover every arm."""
        return [(arm, seed) for seed in self.seeds for arm in self.arms]


def run_name(arm: str, seed: int) -> str:
    """The run directory of arm ``arm`` with seed ``seed``, under DIR/runs/."""
    return f"{arm}-seed{seed}"


def _seeds(value, where: str) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise ValueError(f"{where}: seeds must be a positive count or a list of seeds, got {value}")
        return tuple(range(1, value + 1))
    if not isinstance(value, list) or not value:
        raise ValueError(
            f"{where}: seeds must be a positive count or a non-empty list of seeds, got {value!r}"
        )
    for s in value:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ValueError(f"{where}: seeds must be non-negative integers, got {s!r}")
    if len(set(value)) != len(value):
        raise ValueError(f"{where}: seeds repeat: {value}")
    return tuple(value)


def _arm(doc, index: int, where: str, given: dict) -> Arm:
    if not isinstance(doc, dict):
        raise ValueError(f"{where}: arm {index + 1} must be a table ([[arm]])")
    name = doc.get("name")
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"{where}: arm {index + 1}: name must match [a-z0-9-]+, got {name!r}")
    at = f"{where}: arm {name}"
    for key in doc:
        if key not in ARM_KEYS:
            raise ValueError(f"{at}: unknown key {key} (known: {', '.join(sorted(ARM_KEYS))})")
    config_doc = doc.get("config", {})
    if not isinstance(config_doc, dict):
        raise ValueError(f"{at}: config must be a table of config sections")
    if "seed" in config_doc.get("run", {}):
        raise ValueError(f"{at}: config run.seed: the seeds are the spec's seeds")
    overrides = {**{k: doc[k] for k in ARM_KEYS[1:-1] if k in doc}, **given}
    arm = Arm(name, config_doc, overrides)
    try:
        arm.config(0)  # every error now, before any run starts
    except ValueError as exc:
        raise ValueError(f"{at}: {exc}") from None
    return arm


def parse(text: str, where: str, overrides: dict | None = None) -> ExperimentSpec:
    """Validate a spec's TOML text; errors are one line naming ``where``, the arm and the key.

    ``overrides``: [run] keys given on the command line for every arm (None: not given).
    """
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where}: not valid TOML ({exc})") from None
    for key in doc:
        if key not in SPEC_KEYS:
            raise ValueError(f"{where}: unknown key {key} (known: {', '.join(SPEC_KEYS)})")
    if "seeds" not in doc:
        raise ValueError(f"{where}: no seeds (seeds = 20, or a list)")
    seeds = _seeds(doc["seeds"], where)
    arm_docs = doc.get("arm")
    if not isinstance(arm_docs, list) or not arm_docs:
        raise ValueError(f"{where}: no arms (give one or more [[arm]] tables)")
    arms = tuple(_arm(a, i, where, given) for i, a in enumerate(arm_docs))
    names = [a.name for a in arms]
    for name in names:
        if names.count(name) > 1:
            raise ValueError(f"{where}: arm {name}: the name is used by {names.count(name)} arms")
    name = doc.get("name", Path(where).stem)
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"{where}: name must match [a-z0-9-]+, got {name!r}")
    compare = doc.get("compare")
    if compare is None:
        compare = _default_pairs(arms)
    else:
        if not isinstance(compare, list) or not all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(a, str) for a in p) for p in compare
        ):
            raise ValueError(f'{where}: compare must be a list of arm-name pairs, e.g. [["a", "b"]]')
        for a in (a for p in compare for a in p):
            if a not in names:
                raise ValueError(f"{where}: compare: no arm {a!r} (arms: {', '.join(names)})")
        compare = [tuple(p) for p in compare]
    return ExperimentSpec(name, seeds, arms, tuple(compare), text)


def _default_pairs(arms: tuple[Arm, ...]) -> list[tuple[str, str]]:
    """Every pair of arms on the same maze and start."""
    place = {}
    for arm in arms:
        c = arm.config(0)
        place[arm.name] = (c.maze.name, c.run.start or c.maze.default_start)
    names = [a.name for a in arms]
    return [(a, b) for i, a in enumerate(names) for b in names[i + 1 :] if place[a] == place[b]]


def load(source: str, overrides: dict | None = None) -> ExperimentSpec:
    """A spec file, or a built-in spec by name (``paper``, ``paper-params``)."""
    path = Path(source)
    if source in BUILTINS and not path.exists():
        path = BUILTIN_DIR / f"{source}.toml"
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ValueError(f"{source}: no such spec file (or a built-in spec: {', '.join(BUILTINS)})") from None
    except UnicodeDecodeError:
        raise ValueError(f"{source}: not a text file") from None
    return parse(text, source, overrides)
