"""The simulated robot and its trials (paper §2.1 and §5; docs/model.md).

The trial contract, honoured by the simulated worker, the real-robot worker
and the tests: a rule set (R, 6), a maze, a start and a seed give a
:class:`TrialResult`. Each step: sense -> infer θ -> move -> check collision.
A trial ends at a collision or after ``max_steps`` steps (2000 = 200 s).

:func:`run_trials` runs a batch of rule sets through one compiled kernel
(``shared.kernel.trials``); each robot has its own loop and arithmetic, so each
result is bit-identical to running that rule set alone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from shared import checks, kernel
from shared.credit import BLAME_WINDOW, uncovered_situations
from shared.fuzzy import FuzzySystem
from shared.maze import MAX_RANGE, SENSOR_ANGLES, Maze
from shared.rules import N_SENSORS, validate_rule_sets

MAX_STEPS = 2000
"""Steps in a full trial by default (``[trial] max_steps``): 200 s of simulated time at dt = 0.1 s.
Not ``shared.protocol.MAX_REQUEST_STEPS``, the most a request may ask for."""
CHUNK_WORK = 2 * 10**6
"""Rule evaluations plus ray-box tests per kernel call between checks for abandoning (~0.01 s)."""


class Abandoned(Exception):
    """Trials stopped early because their caller's ``abandon`` check said so."""


@dataclass(frozen=True)
class Robot:
    """The simulated robot. Speeds in m/s and rad/s, lengths in m, times in s, angles in rad."""

    speed: float = 0.1
    dt: float = 0.1
    max_turn_rate: float = 0.5
    radius: float = 0.1
    sensor_angles: tuple[float, ...] = SENSOR_ANGLES
    max_range: float = MAX_RANGE
    noise_bias: float = 0.0
    noise_sigma: float = 0.0

    def __post_init__(self) -> None:
        for name in ("speed", "dt", "radius", "max_range"):
            object.__setattr__(self, name, checks.number(f"robot {name}", getattr(self, name), positive=True))
        for name in ("max_turn_rate", "noise_sigma"):
            object.__setattr__(self, name, checks.number(f"robot {name}", getattr(self, name), low=0.0))
        object.__setattr__(self, "noise_bias", checks.number("robot noise_bias", self.noise_bias))
        angles = checks.numbers("robot sensor_angles", self.sensor_angles)
        if len(angles) != N_SENSORS:
            raise ValueError(
                f"robot sensor_angles must hold {N_SENSORS} angles (one per rule input field), "
                f"got {len(angles)}"
            )
        object.__setattr__(self, "sensor_angles", angles)


@dataclass
class TrialResult:
    """What one trial reports.

    distance: D, the largest straight-line distance (m) from the start reached at any step.
    fitness: the rule set's fitness, D (Pitt1); Mich1's per-rule fitness is activity × D.
    collided: the trial ended in a collision.
    steps: steps run (1 step = dt s).
    activity: (R,) float64, per rule the sum of its firing strength over steps where >= τ.
    trajectory: (steps, 3) float32, the pose (x m, y m, heading rad) after each step;
        empty (0, 3) when not recorded.
    seed: the seed of the trial's sensor noise.
    progress, blame, uncovered, uncovered_steps: the per-rule credit of the trial, as
        ``shared.credit.Credit`` describes (empty when a trial did not report them).
    wall_time: s of wall-clock time the trial took on a real (or stand-in) robot; None in the simulator.
    """

    distance: float
    fitness: float
    collided: bool
    steps: int
    activity: np.ndarray
    trajectory: np.ndarray
    seed: int = 0
    progress: np.ndarray = field(default_factory=lambda: np.zeros(0))
    blame: np.ndarray = field(default_factory=lambda: np.zeros(0))
    uncovered: np.ndarray = field(default_factory=lambda: np.zeros((0, N_SENSORS), np.int64))
    uncovered_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    wall_time: float | None = None

    def summary(self, robot: Robot | None = None) -> str:
        """One line: D, fitness, survival, steps and active rules."""
        dt = (robot or Robot()).dt
        end = "collided" if self.collided else "survived"
        active = int(np.count_nonzero(self.activity))
        return (
            f"D={self.distance:.3f} m fitness={self.fitness:.3f} {end} after "
            f"{self.steps * dt:.1f} s ({self.steps} steps), {active}/{len(self.activity)} rules active"
        )


_ROBOT, _FUZZY = Robot(), FuzzySystem()
"""The defaults, made once: building and validating them costs more than a short trial."""


def sensor_normal(seed: object, step: object, sensor: object) -> np.ndarray:
    """The standard normal z of trial seed, step (from 0) and sensor (0..4); each broadcasts.

    A sensor's noise at that step is noise_bias + noise_sigma · z (m). Counter-based
    (SplitMix64 and Box-Muller, docs/model.md): a function of its three inputs only,
    so any implementation reproduces it without numpy's generators.
    """
    seeds, steps, sensors = np.broadcast_arrays(
        np.asarray(seed, dtype=np.uint64),
        np.asarray(step, dtype=np.int64),
        np.asarray(sensor, dtype=np.int64),
    )
    out = np.empty(seeds.shape)
    kernel.sensor_normals(
        *(np.ascontiguousarray(v.ravel()) for v in (seeds, steps, sensors)), N_SENSORS, out.ravel()
    )
    return out


ADEQUATE_FRACTION = 0.4
"""An adequate trial reaches at least this fraction of the maze's diagonal (docs/model.md)."""


def is_adequate(
    result: TrialResult, maze: Maze, max_steps: int = MAX_STEPS, fraction: float = ADEQUATE_FRACTION
) -> bool:
    """Adequate (docs/model.md): no collision in the full trial and D >= fraction × the maze's diagonal."""
    return not result.collided and result.steps >= max_steps and result.distance >= fraction * maze.diagonal


def best_index(results: list[TrialResult], among: list[bool] | None = None) -> int:
    """The index of the fittest result (the first on ties), optionally among those flagged True."""
    indices = [i for i in range(len(results)) if among is None or among[i]]
    return max(indices, key=lambda i: results[i].fitness)


def run_trial(
    rules: np.ndarray,
    maze: Maze,
    start: str | None = None,
    seed: int = 0,
    **kwargs: object,
) -> TrialResult:
    """One trial of one rule set (R, 6); keyword arguments as :func:`run_trials`."""
    return run_trials(np.asarray(rules)[None], maze, start=start, seeds=[seed], **kwargs)[0]


def run_trials(
    rule_sets: np.ndarray,
    maze: Maze,
    start: str | None = None,
    seeds: object = None,
    *,
    robot: Robot | None = None,
    fuzzy: FuzzySystem | None = None,
    max_steps: int = MAX_STEPS,
    record_trajectory: bool = True,
    credit: bool = True,
    blame_window: int = BLAME_WINDOW,
    abandon: Callable[[], bool] | None = None,
) -> list[TrialResult]:
    """Trials of rule sets (B, R, 6) in lock-step, one seed (B,) each (default 0).

    credit: compute the per-rule credit (progress, blame, uncovered; ``shared.credit``), which
    only Mich1's credit variants use; without it those fields are empty and the trial is faster.
    blame_window: steps before a collision whose taking-part rules are blamed (``blame``).
    With ``abandon``, the steps run in chunks of about :data:`CHUNK_WORK` and
    ``abandon()`` is asked between chunks; True stops the trials with
    :class:`Abandoned`. Chunks continue the trials exactly: the results are
    bit-identical to one unbroken run.
    """
    robot = robot or _ROBOT
    fuzzy = fuzzy or _FUZZY
    rule_sets = validate_rule_sets(rule_sets, n_input_mfs=fuzzy.n_input_mfs, n_output_mfs=fuzzy.n_output_mfs)
    n_batch, n_rules = rule_sets.shape[:2]
    seeds = np.zeros(n_batch, dtype=np.int64) if seeds is None else np.asarray(seeds)
    if seeds.shape != (n_batch,):
        raise ValueError(f"need one seed per rule set: {n_batch} rule sets, seeds {seeds.shape}")
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    if blame_window < 0:
        raise ValueError(f"blame_window must be >= 0 steps, got {blame_window}")
    x0, y0, psi0 = maze.start_pose(start)
    if maze.clearance(x0, y0) <= robot.radius:
        raise ValueError(
            f"{maze.name}: start ({x0:g}, {y0:g}) is within the robot radius "
            f"{robot.radius:g} m of a wall or obstacle"
        )
    n_sensors = len(robot.sensor_angles)
    start_pose = np.array([x0, y0, psi0])
    pose = np.tile(start_pose, (n_batch, 1))
    distance = np.zeros(n_batch)
    collided = np.zeros(n_batch, dtype=np.bool_)
    steps = np.zeros(n_batch, dtype=np.int64)
    activity = np.zeros((n_batch, n_rules))
    trajectory = np.zeros((n_batch, max_steps if record_trajectory else 0, 3), dtype=np.float32)
    window = max(min(blame_window, max_steps), 1) if credit else 1
    recent = np.zeros((n_batch, window, n_rules if credit else 0))
    progress = np.zeros((n_batch, n_rules if credit else 0))
    blame = np.zeros((n_batch, n_rules if credit else 0))
    situations = np.full((n_batch, max_steps if credit else 0), -1, dtype=np.int64)
    work_per_step = n_batch * (n_rules + n_sensors * (len(maze.obstacles) + 1))
    chunk = max_steps if abandon is None else max(1, CHUNK_WORK // work_per_step)
    args = (
        rule_sets,
        start_pose,
        seeds.astype(np.uint64),
        np.array(
            [
                *(robot.speed, robot.dt, robot.max_turn_rate, robot.radius, robot.max_range),
                *(robot.noise_bias, robot.noise_sigma),
            ]
        ),
        np.array(robot.sensor_angles),
        np.array(fuzzy.input_centres),
        np.array(fuzzy.output_centres),
        float(fuzzy.cutoff),
    )
    state = (
        *(*maze.size, maze._boxes, pose, distance, collided, steps, activity, trajectory),
        *(bool(credit), int(blame_window), recent, progress, blame, situations),
    )
    until = 0
    while until < max_steps:
        until = min(until + chunk, max_steps)
        kernel.trials(*args, until, *state)
        if collided.all():
            break
        if until < max_steps and abandon is not None and abandon():
            raise Abandoned(f"abandoned after {until} of {max_steps} steps")
    results = [
        TrialResult(
            distance=float(distance[b]),
            fitness=float(distance[b]),
            collided=bool(collided[b]),
            steps=int(steps[b]),
            activity=activity[b].copy(),
            trajectory=trajectory[b, : steps[b] if record_trajectory else 0].copy(),
            seed=int(seeds[b]),
            progress=progress[b].copy(),
            blame=blame[b].copy(),
        )
        for b in range(n_batch)
    ]
    if credit:
        for b, result in enumerate(results):
            result.uncovered, result.uncovered_steps = uncovered_situations(
                situations[b, : steps[b]], fuzzy.n_input_mfs
            )
    return results


def drive(
    x: float, y: float, heading: float, v: float, omega: float, dt: float
) -> tuple[float, float, float]:
    """One exact arc step of a base told forward speed ``v`` m/s and turn rate ``omega`` rad/s
    (counter-clockwise +, as ROS's angular.z) for ``dt`` s: the kernel's step with θ = ω and ω_max = −π,
    so the heading changes by ω·dt, wrapped to [−π, π)."""
    return kernel.move(float(x), float(y), float(heading), float(omega), float(v), float(dt), -math.pi)
