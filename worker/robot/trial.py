"""One trial on a robot as a pure control loop: readings in, commands out, a TrialResult at the end.

No I/O here: ``worker.robot.backend`` feeds it the readings it hears and
publishes the commands it returns. The loop is the simulator's (docs/robot.md,
"A real robot"): at each new range reading, infer θ with the rule set, command
linear.x = the robot's speed and angular.z = −ω_max·θ/π (ROS turns
counter-clockwise positive, the paper's θ clockwise), both clamped. The pose
comes from odometry, relative to the pose at the trial's first reading and
placed at the maze's start pose, so the trajectory draws on the maze. D,
activity (the sum of each rule's firing strength where >= τ), Mich1's per-rule
credit, steps and the collision flag are reckoned as the simulator reckons them: a step is a
command followed by the motion it causes, seen at the next reading; a
collision (bumper, or a range under the stop distance) ends the trial after
its step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.credit import BLAME_WINDOW, trial_credit
from shared.fuzzy import FuzzyController, FuzzySystem
from shared.ros.messages import Pose
from shared.sim import Robot, TrialResult


@dataclass(frozen=True)
class Limits:
    """Safety limits: |linear.x| <= max_speed m/s, |angular.z| <= max_turn_rate rad/s;
    a range under stop_distance m is a collision (None: the robot's radius)."""

    max_speed: float = math.inf
    max_turn_rate: float = math.inf
    stop_distance: float | None = None


def command(theta: float, robot: Robot, limits: Limits) -> tuple[float, float]:
    """(linear.x m/s, angular.z rad/s) for steering angle θ rad (+ = clockwise), clamped."""
    v = min(robot.speed, limits.max_speed)
    w = -robot.max_turn_rate * theta / math.pi
    w = min(max(w, -limits.max_turn_rate), limits.max_turn_rate)
    return v, w


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class RobotTrial:
    """The control loop of one trial; feed :meth:`step` each new reading until it returns None.

    rules (R, 6); start: the maze's start pose (x m, y m, heading rad) the
    trajectory is drawn from; max_steps: the trial's length in control steps,
    also ended by the robot clock reaching max_steps · dt after the first reading.
    The per-step record (raw firing strengths, readings, distance from the start)
    gives the result's per-rule credit through ``shared.credit.trial_credit``,
    the kernel's own arithmetic (if ``credit``; else those fields are empty).
    """

    def __init__(
        self,
        rules: np.ndarray,
        start: tuple[float, float, float],
        robot: Robot,
        fuzzy: FuzzySystem,
        max_steps: int,
        limits: Limits = Limits(),
        seed: int = 0,
        blame_window: int = BLAME_WINDOW,
        credit: bool = True,
    ) -> None:
        self.controller = FuzzyController(rules, fuzzy)
        self.start, self.robot, self.fuzzy, self.max_steps, self.limits, self.seed = (
            start,
            robot,
            fuzzy,
            max_steps,
            limits,
            seed,
        )
        self.blame_window, self.credit = blame_window, credit
        self.stop_distance = robot.radius if limits.stop_distance is None else limits.stop_distance
        self.steps = 0
        self.collided = False
        self.distance = 0.0
        self.activity = np.zeros(len(self.controller.rules))
        self._strengths: list[np.ndarray] = []  # raw firing strengths (R,) per step
        self._readings: list[np.ndarray] = []  # the five distances (m) per step
        self._away: list[float] = []  # distance (m) from the start after each step
        self._poses: list[tuple[float, float, float]] = []
        self._origin: Pose | None = None

    def _place(self, pose: Pose) -> tuple[float, float, float]:
        """The odometry pose relative to the trial's first one, placed at the maze's start pose."""
        o = self._origin
        dx, dy = pose.x - o.x, pose.y - o.y
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        fx, fy = c * dx + s * dy, -s * dx + c * dy  # in the first pose's frame
        x0, y0, h0 = self.start
        c0, s0 = math.cos(h0), math.sin(h0)
        return x0 + c0 * fx - s0 * fy, y0 + s0 * fx + c0 * fy, _wrap(h0 + pose.yaw - o.yaw)

    def step(
        self, distances: np.ndarray, nearest: float, t: float, pose: Pose, bumper: bool = False
    ) -> tuple[float, float] | None:
        """One reading: five distances (m, rule-field order), the nearest range of the scan (m), its
        stamp t (s, robot clock), the latest odometry and bumper. The command, or None: trial over."""
        if self._origin is None:
            self._origin, self._t0 = pose, t
        else:
            x, y, h = self._place(pose)
            away = math.hypot(x - self.start[0], y - self.start[1])
            self.distance = max(self.distance, away)
            self._poses.append((x, y, h))
            self._away.append(away)
            if bumper or nearest < self.stop_distance:
                self.collided = True
                return None
            dt = self.robot.dt
            if self.steps >= self.max_steps or t - self._t0 >= self.max_steps * dt - 0.5 * dt:
                return None
        d = np.asarray(distances, dtype=float)[None]
        w = self.controller.strengths(d)[0]
        self.activity += np.where(w >= self.fuzzy.cutoff, w, 0.0)
        self._strengths.append(w)
        self._readings.append(d[0])
        self.steps += 1
        return command(float(self.controller.steer(d)[0]), self.robot, self.limits)

    def result(self, wall_time: float) -> TrialResult:
        """The trial's TrialResult (fitness = D), its trajectory the poses after each step seen."""
        trajectory = np.array(self._poses, dtype=np.float32).reshape(-1, 3)
        result = TrialResult(
            distance=self.distance,
            fitness=self.distance,
            collided=self.collided,
            steps=self.steps,
            activity=self.activity.copy(),
            trajectory=trajectory,
            seed=self.seed,
            wall_time=wall_time,
        )
        if self.credit:
            n_rules = len(self.activity)
            credit = trial_credit(
                np.array(self._strengths).reshape(-1, n_rules),
                np.array(self._away),
                self.collided,
                np.array(self._readings).reshape(-1, 5),
                self.fuzzy,
                self.blame_window,
            )
            result.progress, result.blame = credit.progress, credit.blame
            result.uncovered, result.uncovered_steps = credit.uncovered, credit.uncovered_steps
        return result
