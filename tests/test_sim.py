import itertools
import math

import numpy as np
import pytest

from shared.maze import Maze
from shared.rules import random_rule_set
from shared.sim import MAX_STEPS, Robot, is_adequate, run_trial, run_trials, sensor_normal

EMPTY = Maze(size=(10.0, 10.0), starts={"centre": (5.0, 5.0, 0.0)}, name="empty")


def constant_steering(out_mf: int) -> np.ndarray:
    """All 243 input combinations with one output: θ is that MF's centre everywhere."""
    combos = np.array(list(itertools.product((1, 2, 3), repeat=5)))
    return np.column_stack([combos, np.full(len(combos), out_mf)])


@pytest.mark.parametrize("out_mf, theta", [(13, math.pi / 2), (7, -math.pi / 4), (16, 7 * math.pi / 8)])
def test_constant_steering_traces_the_analytic_circle(out_mf, theta):
    robot = Robot()
    res = run_trial(constant_steering(out_mf), EMPTY, max_steps=1000)
    assert not res.collided and res.steps == 1000
    omega = robot.max_turn_rate * theta / math.pi  # rad/s, clockwise for theta > 0
    radius = robot.speed / abs(omega)
    # clockwise from heading +x: the centre lies to the right, at -y
    cx, cy = 5.0, 5.0 - math.copysign(radius, omega)
    traj = res.trajectory.astype(float)
    np.testing.assert_allclose(np.hypot(traj[:, 0] - cx, traj[:, 1] - cy), radius, atol=1e-5)
    t = robot.dt * np.arange(1, 1001)
    expected_heading = np.angle(np.exp(-1j * omega * t))
    np.testing.assert_allclose(
        np.angle(np.exp(1j * traj[:, 2]) / np.exp(1j * expected_heading)), 0, atol=1e-5
    )
    assert res.distance == pytest.approx(2 * radius, abs=1e-6)


def test_straight_line_until_collision_at_contact():
    robot = Robot()
    res = run_trial(constant_steering(9), EMPTY)  # θ = 0: straight ahead towards x = 10
    assert res.collided
    assert res.steps in (490, 491)  # contact after 4.9 m at 0.01 m a step, up to rounding
    assert 10.0 - res.trajectory[-1, 0] <= robot.radius + 1e-6
    assert 10.0 - res.trajectory[-2, 0] > robot.radius
    assert res.distance == pytest.approx(res.trajectory[-1, 0] - 5.0, abs=1e-5)


def test_trial_reports_documented_shapes():
    rules = random_rule_set(np.random.default_rng(0), 50)
    res = run_trial(rules, Maze.builtin("warehouse"), start="open", seed=3)
    assert res.activity.shape == (50,) and res.activity.dtype == np.float64
    assert res.trajectory.shape == (res.steps, 3) and res.trajectory.dtype == np.float32
    assert 1 <= res.steps <= MAX_STEPS
    assert res.fitness == res.distance
    assert np.all(res.activity >= 0)
    assert res.seed == 3


def test_activity_accumulates_strengths_at_or_above_cutoff():
    from shared.fuzzy import FuzzyController

    maze = Maze.builtin("corridor")
    rules = random_rule_set(np.random.default_rng(4), 30)
    res = run_trial(rules, maze)
    poses = np.vstack([[maze.start_pose()], res.trajectory[:-1].astype(float)])
    # recompute from the recorded poses (float32, so only approximately)
    w = FuzzyController(rules).strengths(maze.sense(poses[:, 0], poses[:, 1], poses[:, 2]))
    expected = np.where(w >= 0.01, w, 0).sum(axis=0)
    np.testing.assert_allclose(res.activity, expected, rtol=1e-3, atol=1e-3)


def test_same_seed_same_trial_bit_for_bit_and_noise_uses_the_seed():
    rules = random_rule_set(np.random.default_rng(1), 50)
    maze = Maze.builtin("warehouse")
    noisy = Robot(noise_sigma=0.05, noise_bias=0.01)
    a = run_trial(rules, maze, seed=7, robot=noisy)
    b = run_trial(rules, maze, seed=7, robot=noisy)
    c = run_trial(rules, maze, seed=8, robot=noisy)
    assert a.distance == b.distance and a.steps == b.steps
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    np.testing.assert_array_equal(a.activity, b.activity)
    assert not np.array_equal(a.activity, c.activity)


@pytest.mark.parametrize("noise_sigma", [0.0, 0.1])
def test_batched_trials_equal_one_by_one(noise_sigma):
    rule_sets = random_rule_set(np.random.default_rng(2), 50, size=(24,))
    seeds = np.arange(100, 124)
    maze = Maze.builtin("warehouse")
    robot = Robot(noise_sigma=noise_sigma)
    batch = run_trials(rule_sets, maze, start="open", seeds=seeds, robot=robot)
    for i in (0, 5, 23):
        alone = run_trial(rule_sets[i], maze, start="open", seed=int(seeds[i]), robot=robot)
        assert batch[i].distance == alone.distance and batch[i].steps == alone.steps
        np.testing.assert_array_equal(batch[i].trajectory, alone.trajectory)
        np.testing.assert_array_equal(batch[i].activity, alone.activity)
    reordered = run_trials(rule_sets[::-1], maze, start="open", seeds=seeds[::-1], robot=robot)
    assert [r.distance for r in reordered[::-1]] == [r.distance for r in batch]


def test_adequate_needs_full_time_and_distance():
    crash = run_trial(constant_steering(9), EMPTY)
    assert not is_adequate(crash, EMPTY)  # collided
    circle = run_trial(constant_steering(13), EMPTY)  # D = 0.8 m, the circle's diameter
    assert circle.steps == MAX_STEPS and not circle.collided
    assert not is_adequate(circle, EMPTY)  # 0.8 m < 0.4 x 14.1 m
    small = Maze(size=(1.4, 1.4), starts={"s": (0.7, 1.15, 0.0)})  # 0.4 x diagonal = 0.79 m
    assert is_adequate(run_trial(constant_steering(13), small), small)
    assert not is_adequate(run_trial(constant_steering(13), small, max_steps=100), small)


def test_start_too_close_to_a_wall_and_bad_seeds_are_refused():
    maze = Maze(size=(4, 4), starts={"s": (0.05, 2.0, 0.0)})
    with pytest.raises(ValueError, match="within the robot radius"):
        run_trial(constant_steering(9), maze)
    with pytest.raises(ValueError, match="one seed per rule set"):
        run_trials(np.ones((2, 3, 6), dtype=int), Maze.builtin("corridor"), seeds=[1])
    with pytest.raises(ValueError, match="rule set 1: rule 0, field out"):
        bad = np.ones((2, 3, 6), dtype=int)
        bad[1, 0, 5] = 99
        run_trials(bad, Maze.builtin("corridor"))


def test_trials_in_chunks_equal_one_unbroken_run_and_stop_when_abandoned(monkeypatch):
    from shared import sim

    rule_sets = random_rule_set(np.random.default_rng(5), 243, size=(6,))
    rule_sets[0] = constant_steering(13)  # circles: runs all 700 steps
    maze = Maze.builtin("warehouse")
    kwargs = {"start": "open", "seeds": np.arange(6), "max_steps": 700}
    whole = run_trials(rule_sets, maze, **kwargs)
    monkeypatch.setattr(sim, "CHUNK_WORK", 1)  # one step per kernel call
    asked = []
    chunked = run_trials(rule_sets, maze, **kwargs, abandon=lambda: bool(asked.append(1)))
    assert len(asked) == 699 and whole[0].steps == 700
    for a, b in zip(whole, chunked):
        assert (a.distance, a.steps, a.collided) == (b.distance, b.steps, b.collided)
        for field in ("activity", "trajectory", "progress", "blame", "uncovered", "uncovered_steps"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert any(r.collided and r.blame.any() for r in whole)  # blame windows spanning many chunks
    calls = iter(range(700))
    with pytest.raises(sim.Abandoned, match="abandoned after 3 of 700 steps"):
        run_trials(rule_sets, maze, **kwargs, abandon=lambda: next(calls) == 2)


def _splitmix64(seed: int, i: int) -> int:
    z = (seed + (i + 1) * 0x9E3779B97F4A7C15) % 2**64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) % 2**64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) % 2**64
    return z ^ (z >> 31)


def _normal(seed: int, step: int, sensor: int) -> float:
    """docs/model.md's noise generator, written out with Python integers."""
    k = 5 * step + sensor
    a, b = _splitmix64(seed, 2 * k), _splitmix64(seed, 2 * k + 1)
    u1, u2 = ((a >> 11) + 1) * 2.0**-53, (b >> 11) * 2.0**-53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def test_sensor_noise_is_the_documented_counter_based_normal():
    assert _splitmix64(0, 0) == 0xE220A8397B1DCDAF and _splitmix64(0, 1) == 0x6E789E6AA1B965F4  # reference
    vector = [  # docs/model.md
        ((0, 0, 0), -0.452757740217458),
        ((7, 0, 0), 1.3649922974572282),
        ((7, 0, 1), -0.39652397525381783),
        ((7, 1999, 4), 0.6298367081048651),
        ((2**63 - 1, 999999, 4), -1.517698515848148),
    ]
    for args, z in vector:
        assert float(sensor_normal(*args)) == _normal(*args) == z
    rng = np.random.default_rng(3)
    seeds, steps, sensors = rng.integers(0, 2**63, 500), rng.integers(0, 10**6, 500), rng.integers(0, 5, 500)
    got = sensor_normal(seeds, steps, sensors)
    assert got.tolist() == [_normal(int(a), int(b), int(c)) for a, b, c in zip(seeds, steps, sensors)]
    many = sensor_normal(np.arange(400)[:, None], np.arange(500)[None, :], 2)  # 200 000 draws
    assert abs(many.mean()) < 0.01 and abs(many.std() - 1) < 0.01


def test_a_trial_senses_through_bias_plus_sigma_times_the_steps_normal():
    from shared.fuzzy import FuzzyController

    rules = constant_steering(13)
    robot = Robot(noise_sigma=0.3, noise_bias=0.1)
    room = Maze(size=(4.0, 3.0), starts={"s": (1.0, 1.2, 0.3)})  # every reading under 5 m
    one = run_trial(rules, room, seed=9, robot=robot, max_steps=1)
    clean = room.sense(*room.start_pose())
    noisy = np.clip(clean + (0.1 + 0.3 * sensor_normal(9, 0, np.arange(5))), 0.0, 5.0)
    w = FuzzyController(rules).strengths(noisy)
    np.testing.assert_array_equal(one.activity, np.where(w >= 0.01, w, 0.0))
    assert not np.array_equal(one.activity, run_trial(rules, room, seed=9, max_steps=1).activity)
