"""Mich1's per-rule credit fields: the kernel's and the pure function's agree, and mean what they say."""

import dataclasses

import numpy as np
import pytest

from coordinator.engines.mich1 import Mich1, Mich1Config, niche_sizes
from shared import kernel
from shared.credit import trial_credit, uncovered_situations
from shared.fuzzy import FuzzyController, FuzzySystem
from shared.maze import Maze
from shared.protocol import Request, decode_reply, decode_request, encode_reply, encode_request
from shared.rules import random_rule_set
from shared.sim import Robot, TrialResult, run_trial, run_trials


def replay(rules, maze, start=None, max_steps=2000):
    """A trial stepped from Python through the public primitives: the per-step record a robot keeps.

    Returns strengths (T, R), distance from the start (T,), readings (T, 5), collided.
    """
    controller, robot = FuzzyController(rules), Robot()
    x, y, psi = maze.start_pose(start)
    x0, y0 = x, y
    strengths, distance, readings = [], [], []
    for _ in range(max_steps):
        d = maze.sense(x, y, psi, robot.sensor_angles, robot.max_range)
        readings.append(d)
        strengths.append(controller.strengths(d))
        theta = float(controller.steer(d))
        x, y, psi = kernel.move(x, y, psi, theta, robot.speed, robot.dt, robot.max_turn_rate)
        distance.append(np.hypot(x - x0, y - y0))
        if maze.collides(x, y, robot.radius):
            return np.array(strengths), np.array(distance), np.array(readings), True
    return np.array(strengths), np.array(distance), np.array(readings), False


@pytest.mark.parametrize("seed, n_rules, window", [(1, 60, 30), (1, 5, 30), (2, 5, 7), (3, 60, 0)])
def test_pure_credit_equals_the_kernels(seed, n_rules, window):
    maze = Maze.builtin("corridor")
    rules = random_rule_set(np.random.default_rng(seed), n_rules)
    result = run_trial(rules, maze, blame_window=window, max_steps=600)
    strengths, distance, readings, collided = replay(rules, maze, max_steps=600)
    assert (len(distance), collided) == (result.steps, result.collided)
    credit = trial_credit(strengths, distance, collided, readings, blame_window=window)
    np.testing.assert_array_equal(credit.progress, result.progress)
    np.testing.assert_array_equal(credit.blame, result.blame)
    np.testing.assert_array_equal(credit.uncovered, result.uncovered)
    np.testing.assert_array_equal(credit.uncovered_steps, result.uncovered_steps)
    assert n_rules > 5 or len(result.uncovered)


def test_credit_fields_mean_what_they_say():
    maze = Maze.builtin("corridor")
    collisions = 0
    for seed in range(6):
        rules = random_rule_set(np.random.default_rng(seed), 80)
        result = run_trial(rules, maze, blame_window=20)
        strengths, distance, _, collided = replay(rules, maze)
        taking = np.where(strengths >= FuzzySystem().cutoff, strengths, 0.0)
        silent = result.activity == 0
        assert np.all(result.progress[silent] == 0) and np.all(result.blame[silent] == 0)
        gain = np.diff(np.maximum.accumulate(distance), prepend=0.0)
        np.testing.assert_allclose(result.progress, taking.T @ gain, rtol=1e-9, atol=1e-15)
        if collided:
            collisions += 1
            np.testing.assert_allclose(result.blame, taking[-20:].sum(axis=0), rtol=1e-12)
        else:
            assert np.all(result.blame == 0)
        uncovered_steps = (taking.sum(axis=1) == 0).sum()
        assert result.uncovered_steps.sum() == uncovered_steps
    assert collisions > 0


def test_uncovered_situations_are_the_strongest_mf_per_sensor():
    # one rule that never fires in the open: every step is uncovered
    maze = Maze(size=(20.0, 20.0), starts={"c": (10.0, 10.0, 0.0)})
    result = run_trial(np.array([[1, 1, 1, 1, 1, 9]]), maze, max_steps=50)
    assert result.activity[0] == 0 and result.steps == 50 and not result.collided
    assert np.all(result.blame == 0) and np.all(result.progress == 0)
    # 10 m from every wall: all five readings are at the 5 m range, MF3 (far)
    np.testing.assert_array_equal(result.uncovered, [[3, 3, 3, 3, 3]])
    np.testing.assert_array_equal(result.uncovered_steps, [50])
    codes = np.array([-1, 5, 5, 0, -1, 5, 242])  # base-3 codes, first sensor the lowest digit
    ids, steps = uncovered_situations(codes, 3)
    np.testing.assert_array_equal(ids, [[3, 2, 1, 1, 1], [1, 1, 1, 1, 1], [3, 3, 3, 3, 3]])
    np.testing.assert_array_equal(steps, [3, 1, 1])


def test_bad_per_step_records_are_refused():
    with pytest.raises(ValueError, match="strengths"):
        trial_credit(np.zeros((5, 3)), np.zeros(4), False)
    with pytest.raises(ValueError, match="readings"):
        trial_credit(np.zeros((5, 3)), np.zeros(5), False, readings=np.zeros((5, 4)))
    with pytest.raises(ValueError, match="blame_window"):
        trial_credit(np.zeros((5, 3)), np.zeros(5), False, blame_window=-1)


def credit_result(n_rules, activity, progress, blame, uncovered=(), steps=()):
    return TrialResult(
        distance=1.0,
        fitness=1.0,
        collided=True,
        steps=100,
        activity=np.asarray(activity, float),
        trajectory=np.zeros((0, 3), np.float32),
        progress=np.asarray(progress, float),
        blame=np.asarray(blame, float),
        uncovered=np.asarray(uncovered, np.int64).reshape(-1, 5),
        uncovered_steps=np.asarray(steps, np.int64),
    )


def test_strength_moves_only_for_rules_that_fired():
    config = Mich1Config(rules=8, parents=4, credit="strength", rate=0.5, blame_weight=0.01)
    engine = Mich1(config, seed=1)
    engine.strength = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    rules = engine.genes.copy()
    activity = [2.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    progress = [8.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    blame = [0.0, 0.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    engine.tell([credit_result(8, activity, progress, blame)])
    # rule 0: 0 + 0.5 (8/2 - 0) = 2; rule 2: 2 + 0.5 (-0.01 * 100 / 1 - 2) = 0.5; the rest unchanged
    kept = {tuple(r): s for r, s in zip(engine.genes[:4].tolist(), engine.strength[:4])}
    assert kept == {tuple(rules[i]): s for i, s in ((7, 7.0), (6, 6.0), (5, 5.0), (4, 4.0))}
    engine = Mich1(config, seed=1)
    engine.strength = np.array([0.0, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0])
    engine.tell([credit_result(8, activity, progress, blame)])
    np.testing.assert_array_equal(engine.strength, [3.0, 2.0, 1.0, 0.5] + [1.625] * 4)
    np.testing.assert_array_equal(engine.genes[:4], rules[[3, 0, 1, 2]])  # by strength, ties by index


def test_covering_turns_the_most_visited_uncovered_situations_into_rules():
    config = Mich1Config(rules=20, parents=5, credit="zcs", covering=2)
    engine = Mich1(config, seed=2)
    situations = [[1, 1, 1, 1, 1], [3, 3, 3, 3, 3], [2, 1, 2, 1, 2]]
    engine.tell([credit_result(20, np.ones(20), np.zeros(20), np.zeros(20), situations, [4, 9, 4])])
    np.testing.assert_array_equal(engine.genes[-2:, :5], [[3, 3, 3, 3, 3], [1, 1, 1, 1, 1]])
    assert np.all((engine.genes[-2:, 5] >= 1) & (engine.genes[-2:, 5] <= 17))


def test_niche_shares_strength_among_rules_of_one_antecedent():
    config = Mich1Config(rules=6, parents=2, credit="niche", rate=1.0, covering=0)
    engine = Mich1(config, seed=3)
    rules = np.array([[1, 1, 1, 1, 1, 5]] * 3 + [[2, 2, 2, 2, 2, 9], [3, 3, 3, 3, 3, 9], [3, 3, 3, 3, 3, 1]])
    engine.genes = rules.copy()
    assert niche_sizes(rules).tolist() == [3, 3, 3, 1, 2, 2]
    # strengths after the trial (rate 1: the payoff per unit activity): 0.01, 0.01, 0.01, 0.005, 0.008, 0
    progress = [0.01, 0.01, 0.01, 0.005, 0.008, 0.0]
    engine.tell([credit_result(6, np.ones(6), progress, np.zeros(6))])
    # shared: 0.0033 for each copy, 0.005, 0.004, 0: the lone rule and the better of the two far rules
    np.testing.assert_array_equal(engine.genes[:2], rules[[3, 4]])
    plain = Mich1(dataclasses.replace(config, credit="zcs"), seed=3)
    plain.genes = rules.copy()
    plain.tell([credit_result(6, np.ones(6), progress, np.zeros(6))])
    np.testing.assert_array_equal(plain.genes[:2], rules[[0, 1]])  # unshared: two copies of one rule


def test_a_credit_that_needs_credit_fields_says_so():
    result = credit_result(200, np.ones(200), [], [])
    with pytest.raises(ValueError, match="needs the trial's per-rule progress and blame"):
        Mich1(Mich1Config(credit="zcs")).tell([result])
    Mich1(Mich1Config(credit="paper")).tell([result])  # the paper's credit needs only the totals
    with pytest.raises(ValueError, match="mich1.credit must be one of paper, progress, strength, zcs, niche"):
        Mich1Config(credit="bucket")


def test_credit_fields_cross_the_wire_exactly():
    maze = Maze.builtin("corridor")
    rules = random_rule_set(np.random.default_rng(1), 5)
    result = run_trial(rules, maze, blame_window=12)
    assert len(result.uncovered) and result.collided
    (back,) = decode_reply(encode_reply("1", "w", [result], 0.0), 1)
    for name in ("progress", "blame", "uncovered", "uncovered_steps", "activity"):
        np.testing.assert_array_equal(getattr(back, name), getattr(result, name), err_msg=name)
    request = Request(rules[None], np.array([3]), maze, None, Robot(), FuzzySystem(), 100, blame_window=12)
    assert decode_request(encode_request(request)).blame_window == 12


def test_trials_without_credit_are_the_same_trials_with_the_credit_fields_empty():
    maze = Maze.builtin("warehouse")
    rule_sets = random_rule_set(np.random.default_rng(4), 30, size=(12,))
    noisy = Robot(noise_sigma=0.05)
    with_credit = run_trials(rule_sets, maze, seeds=np.arange(12), robot=noisy)
    without = run_trials(rule_sets, maze, seeds=np.arange(12), robot=noisy, credit=False)
    assert any(len(r.uncovered) for r in with_credit) and any(r.progress.any() for r in with_credit)
    for a, b in zip(with_credit, without):
        assert (a.distance, a.fitness, a.collided, a.steps, a.seed) == (
            b.distance,
            b.fitness,
            b.collided,
            b.steps,
            b.seed,
        )
        np.testing.assert_array_equal(a.activity, b.activity)
        np.testing.assert_array_equal(a.trajectory, b.trajectory)
        assert len(b.progress) == len(b.blame) == len(b.uncovered) == len(b.uncovered_steps) == 0


@pytest.mark.parametrize(
    "algorithm, credit, needs",
    [("pitt1", None, False), ("mich1", "paper", False), ("mich1", "progress", True), ("mich1", "zcs", True)],
)
def test_trials_compute_credit_only_for_an_engine_that_uses_it(algorithm, credit, needs):
    from coordinator.runs.config import from_dict
    from coordinator.runs.evolve import trial_spec

    doc = {"run": {"algorithm": algorithm}} | ({"mich1": {"credit": credit}} if credit else {})
    config = from_dict(doc)
    assert config.engine.needs_credit is needs and trial_spec(config).credit is needs
    rules = random_rule_set(np.random.default_rng(1), 5)[None]
    request = Request(
        rules, np.array([0]), Maze.builtin("corridor"), None, Robot(), FuzzySystem(), 50, credit=needs
    )
    assert decode_request(encode_request(request)).credit is needs
