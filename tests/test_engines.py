import msgpack
import numpy as np
import pytest

from coordinator import mich1, pitt1
from coordinator.mich1 import Mich1, Mich1Config
from coordinator.operators import mutate, roulette, trial_seeds
from coordinator.pitt1 import Pitt1, Pitt1Config
from shared.rules import random_rule_set, validate_rule_sets
from shared.sim import TrialResult


def fake_results(fitness, n_rules=50, activity=None):
    """TrialResults carrying the given fitness (= D) and per-rule activity."""
    return [
        TrialResult(
            distance=float(f),
            fitness=float(f),
            collided=True,
            steps=10,
            activity=np.ones(n_rules) if activity is None else activity,
            trajectory=np.zeros((0, 3), np.float32),
        )
        for f in fitness
    ]


def test_pitt1_crossover_cuts_only_between_whole_rules():
    rng = np.random.default_rng(0)
    n, n_rules = 5000, 50
    a = np.ones((n, n_rules, 6), dtype=np.int64)
    b = np.full((n, n_rules, 6), 2, dtype=np.int64)
    children = pitt1.crossover(rng, a, b, rate=0.9)
    from_a = children[..., 0] == 1
    assert np.all(children == np.where(from_a[..., None], 1, 2))  # every rule is whole
    head = from_a.sum(axis=1)
    # the head of A then the tail of B: rules 0..cut-1 from A, the rest from B
    assert np.all(from_a == (np.arange(n_rules)[None, :] < head[:, None]))
    crossed = head < n_rules
    assert abs(crossed.mean() - 0.9) < 0.015  # ~0.9: 5000 draws, sd 0.004
    assert set(np.unique(head[crossed])) == set(range(1, n_rules))  # any rule boundary


def test_mich1_crossover_cuts_between_inputs_and_takes_either_output():
    rng = np.random.default_rng(1)
    n = 20000
    a = np.ones((n, 6), dtype=np.int64)
    b = np.full((n, 6), 2, dtype=np.int64)
    children = mich1.crossover(rng, a, b, rate=1.0)
    inputs_from_a = children[:, :5] == 1
    cut = inputs_from_a.sum(axis=1)
    assert np.all(inputs_from_a == (np.arange(5)[None, :] < cut[:, None]))
    assert set(np.unique(cut)) == {1, 2, 3, 4}  # both parents give at least one input
    output_from_a = (children[:, 5] == 1).mean()
    assert abs(output_from_a - 0.5) < 0.015  # sd 0.0035 for 20000 draws
    copies = mich1.crossover(rng, a, b, rate=0.0)
    assert np.all(copies == 1)


def test_mutation_rate_per_point_is_about_the_setting():
    rng = np.random.default_rng(2)
    rules = random_rule_set(rng, 200_000)
    out = mutate(rng, rules, 0.01, 3, 17)
    changed = out != rules
    inputs_changed = changed[:, :5].sum(axis=1)
    assert inputs_changed.max() == 1  # one input field at most per rule
    # binomial sd for 200k rules is 0.00022: tolerance 0.001 (4.5 sd)
    assert abs(inputs_changed.mean() - 0.01) < 0.001
    assert abs(changed[:, 5].mean() - 0.01) < 0.001
    validate_rule_sets(out[None])  # still valid MF ids, and each change is to a different id
    assert np.all(mutate(rng, rules[:1000], 0.0, 3, 17) == rules[:1000])
    assert np.all(mutate(rng, rules[:1000], 1.0, 3, 17)[:, 5] != rules[:1000, 5])


def test_roulette_selection_is_proportional_to_fitness():
    rng = np.random.default_rng(3)
    picks = roulette(rng, np.array([1.0, 2.0, 3.0, 4.0, 0.0]), (200_000,))
    share = np.bincount(picks, minlength=5) / len(picks)
    np.testing.assert_allclose(share, [0.1, 0.2, 0.3, 0.4, 0.0], atol=0.005)
    uniform = np.bincount(roulette(rng, np.zeros(4), (200_000,)), minlength=4) / 200_000
    np.testing.assert_allclose(uniform, 0.25, atol=0.005)  # all-zero fitness: uniform


def test_pitt1_elite_survives_unchanged_first_in_next_generation():
    engine = Pitt1(seed=4)
    before = engine.ask()
    assert before.shape == (40, 50, 6)
    fitness = np.random.default_rng(0).uniform(0, 5, 40)
    engine.tell(fake_results(fitness))
    after = engine.ask()
    np.testing.assert_array_equal(after[0], before[int(np.argmax(fitness))])
    assert engine.generation == 1


def test_mich1_keeps_exactly_its_50_best_rules():
    engine = Mich1(seed=5)
    before = engine.ask()[0]
    assert before.shape == (200, 6)
    activity = np.random.default_rng(1).uniform(0, 100, 200)
    engine.tell(fake_results([2.0], n_rules=200, activity=activity))
    after = engine.ask()[0]
    best = np.argsort(-activity)[:50]
    np.testing.assert_array_equal(after[:50], before[best])
    assert after.shape == (200, 6)


def test_engines_never_produce_invalid_mf_ids_and_resume_from_state():
    rng = np.random.default_rng(6)
    for engine_cls, n_results in ((Pitt1, 40), (Mich1, 1)):
        engine = engine_cls(seed=7)
        for _ in range(15):
            candidates = engine.ask()
            validate_rule_sets(candidates)
            n_rules = candidates.shape[1]
            results = fake_results(rng.uniform(0, 5, n_results), n_rules, rng.uniform(0, 9, n_rules))
            engine.tell(results)
        state = msgpack.unpackb(msgpack.packb(engine.state()), strict_map_key=False)
        twin = engine_cls.from_state(state)
        results = fake_results(rng.uniform(0, 5, n_results), n_rules, rng.uniform(0, 9, n_rules))
        engine.tell(results)
        twin.tell(results)
        np.testing.assert_array_equal(engine.ask(), twin.ask())
        assert twin.generation == engine.generation == 16


def test_same_seed_same_candidates():
    assert np.array_equal(Pitt1(seed=9).ask(), Pitt1(seed=9).ask())
    assert not np.array_equal(Pitt1(seed=9).ask(), Pitt1(seed=10).ask())


def test_trial_seeds_depend_only_on_run_generation_and_index():
    seeds = trial_seeds(1, 3, 40)
    assert len(set(seeds.tolist())) == 40
    np.testing.assert_array_equal(trial_seeds(1, 3, 10), seeds[:10])
    assert not np.array_equal(trial_seeds(1, 4, 40), seeds)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Pitt1Config(population=-1), "pitt1.population must be a positive integer"),
        (lambda: Pitt1Config(crossover=1.2), r"pitt1.crossover is a probability and must lie in \[0, 1\]"),
        (lambda: Mich1Config(mutation=-0.1), r"mich1.mutation is a probability"),
        (lambda: Mich1Config(parents=200), "mich1.parents .* must be fewer than mich1.rules"),
    ],
)
def test_bad_engine_parameters_are_refused(make, message):
    with pytest.raises(ValueError, match=message):
        make()
