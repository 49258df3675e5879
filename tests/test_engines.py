import msgpack
import numpy as np
import pytest

from coordinator.engines import mich1, pitt1
from coordinator.engines.mich1 import Mich1, Mich1Config
from coordinator.engines.operators import mutate, mutate_rest, trial_seeds
from coordinator.engines.pitt1 import Pitt1, Pitt1Config
from coordinator.engines.random_search import RandomSearch, RandomSearchConfig
from coordinator.engines.registry import ENGINES
from shared.rules import random_rule_set, validate_rule_sets
from shared.sim import TrialResult


def fake_results(fitness, n_rules=50, activity=None, seed=0):
    """TrialResults carrying the given fitness (= D) and per-rule activity; random credit fields."""
    rng = np.random.default_rng(seed)
    return [
        TrialResult(
            distance=float(f),
            fitness=float(f),
            collided=True,
            steps=10,
            activity=np.ones(n_rules) if activity is None else activity,
            trajectory=np.zeros((0, 3), np.float32),
            progress=rng.uniform(0, 0.1, n_rules),
            blame=rng.uniform(0, 1, n_rules),
            uncovered=rng.integers(1, 4, (5, 5)),
            uncovered_steps=rng.integers(1, 50, 5),
        )
        for f in fitness
    ]


def pitt1_children(population, fitness, n, crossover=0.9, seed=0):
    u = np.random.default_rng(seed).random((n, 4))
    return pitt1.offspring(population, np.asarray(fitness, float), u, crossover)


def mich1_children(parents, fitness, n, crossover=0.9, seed=0):
    u = np.random.default_rng(seed).random((n, 5))
    return mich1.offspring(parents, np.asarray(fitness, float), u, crossover)


def test_pitt1_crossover_cuts_only_between_whole_rules():
    n_rules = 50
    population = np.stack([np.ones((n_rules, 6), np.int64), np.full((n_rules, 6), 2, np.int64)])
    children = pitt1_children(population, [1.0, 1.0], 20000)
    first = children[..., 0]
    assert np.all(children == first[..., None])  # every rule comes whole from one parent
    switches = (np.diff(first, axis=1) != 0).sum(axis=1)
    assert switches.max() == 1  # the head of A then the tail of B: one cut at most
    # a cut shows when crossover happens (p 0.9) between different parents (p 0.5): 0.45, sd 0.0035
    assert abs((switches == 1).mean() - 0.45) < 0.015
    cut = 1 + np.argmax(np.diff(first, axis=1) != 0, axis=1)
    assert set(np.unique(cut[switches == 1])) == set(range(1, n_rules))  # at any rule boundary


def test_mich1_crossover_cuts_between_inputs_and_takes_either_output():
    parents = np.array([[1, 1, 1, 1, 1, 1], [2, 2, 2, 2, 2, 2]])
    children = mich1_children(parents, [1.0, 1.0], 40000, crossover=1.0)
    inputs = children[:, :5]
    mixed = (inputs != inputs[:, :1]).any(axis=1)  # parents differed: A's inputs, then B's
    assert abs(mixed.mean() - 0.5) < 0.015
    a, b = inputs[mixed, 0], 3 - inputs[mixed, 0]
    cut = (inputs[mixed] == a[:, None]).sum(axis=1)
    assert np.all(inputs[mixed] == np.where(np.arange(5) < cut[:, None], a[:, None], b[:, None]))
    assert set(np.unique(cut)) == {1, 2, 3, 4}  # both parents give at least one input
    output_from_a = (children[mixed, 5] == a).mean()
    assert abs(output_from_a - 0.5) < 0.015  # ~20000 mixed children: sd 0.0035
    assert np.all(mich1_children(parents, [1.0, 0.0], 100, crossover=0.0) == 1)  # copies of A


def mutated(rules, rate, seed=0):
    out = rules.copy()
    mutate_rest(out, np.random.default_rng(seed), rate, -1, 3, 17)
    return out


def test_mutation_rate_per_point_is_about_the_setting():
    rules = random_rule_set(np.random.default_rng(2), 200_000)
    changed = mutated(rules, 0.01) != rules
    inputs_changed = changed[:, :5].sum(axis=1)
    assert inputs_changed.max() == 1  # one input field at most per rule
    # binomial sd for 200k rules is 0.00022: tolerance 0.001 (4.5 sd)
    assert abs(inputs_changed.mean() - 0.01) < 0.001
    assert abs(changed[:, 5].mean() - 0.01) < 0.001
    assert set(np.unique(np.nonzero(changed[:, :5])[1])) == set(range(5))  # any input field
    every = mutated(rules[:5000], 1.0)
    validate_rule_sets(every[None])  # valid MF ids; a mutated field always gets a different id
    assert np.all(every[:, 5] != rules[:5000, 5]) and np.all((every[:, :5] != rules[:5000, :5]).sum(1) == 1)
    new_outputs = np.bincount(every[rules[:5000, 5] == 9, 5], minlength=18)[1:]
    assert new_outputs[8] == 0 and np.delete(new_outputs, 8).min() > 0  # any of the 16 other outputs
    assert np.array_equal(mutated(rules[:1000], 0.0), rules[:1000])


def test_mutation_goes_on_when_its_uniforms_run_out():
    rules = random_rule_set(np.random.default_rng(4), 100_000)
    out, rng = rules.copy(), np.random.default_rng(5)
    reached = mutate(out, rng.random(3 * 10), 0.01, -1, 3, 17)  # uniforms for 10 mutated points only
    assert 0 < reached < 2 * len(out) and (out != rules).any(axis=1).sum() == 10
    mutate_rest(out, rng, 0.01, reached, 3, 17)
    changed = out != rules
    # binomial sd for 100k rules is 0.00031: tolerance 0.0015 (4.8 sd)
    assert abs(changed[:, :5].sum(axis=1).mean() - 0.01) < 0.0015
    assert abs(changed[:, 5].mean() - 0.01) < 0.0015
    assert changed[-2000:].any()  # the rest was reached


def test_roulette_selection_is_proportional_to_fitness():
    marked = np.stack([np.column_stack([np.ones((3, 5), np.int64), np.full(3, k + 1)]) for k in range(5)])
    children = pitt1_children(marked, [1.0, 2.0, 3.0, 4.0, 0.0], 100_000, crossover=0.0)
    share = np.bincount(children[:, 0, 5] - 1, minlength=5) / len(children)
    np.testing.assert_allclose(share, [0.1, 0.2, 0.3, 0.4, 0.0], atol=0.005)
    uniform = pitt1_children(marked[:4], np.zeros(4), 100_000, crossover=0.0)
    np.testing.assert_allclose(np.bincount(uniform[:, 0, 5] - 1) / 100_000, 0.25, atol=0.006)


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
    engine = Mich1(Mich1Config(credit="paper"), seed=5)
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
    engines = [(e, e.config_class()) for e in ENGINES.values()]
    engines += [(Mich1, Mich1Config(credit=credit)) for credit in mich1.CREDITS]
    for engine_cls, config in engines:
        n_results = config.trials_per_generation
        engine = engine_cls(config, seed=7)
        for _ in range(15):
            candidates = engine.ask()
            validate_rule_sets(candidates)
            n_rules = candidates.shape[1]
            results = fake_results(
                rng.uniform(0, 5, n_results),
                n_rules,
                rng.uniform(0, 9, n_rules),
                seed=int(rng.integers(1 << 30)),
            )
            engine.tell(results)
        state = msgpack.unpackb(msgpack.packb(engine.state()), strict_map_key=False)
        twin = engine_cls.from_state(state)
        results = fake_results(
            rng.uniform(0, 5, n_results), n_rules, rng.uniform(0, 9, n_rules), seed=int(rng.integers(1 << 30))
        )
        engine.tell(results)
        twin.tell(results)
        np.testing.assert_array_equal(engine.ask(), twin.ask())
        assert twin.generation == engine.generation == 16


@pytest.mark.parametrize("engine_class", ENGINES.values(), ids=ENGINES)
def test_same_seed_same_candidates_and_the_registry_entry_is_whole(engine_class):
    assert np.array_equal(engine_class(seed=9).ask(), engine_class(seed=9).ask())
    assert not np.array_equal(engine_class(seed=9).ask(), engine_class(seed=10).ask())
    config = engine_class.config_class()
    assert engine_class(seed=9).ask().shape[0] == config.trials_per_generation
    assert engine_class.generations >= 1 and engine_class.summary
    assert all(hasattr(config, key) for key in engine_class.settings)
    assert isinstance(config.needs_credit, bool)


def test_random_search_draws_fresh_rule_sets_whatever_the_results():
    engine = RandomSearch(RandomSearchConfig(population=5, rules=8), seed=4)
    twin = RandomSearch(RandomSearchConfig(population=5, rules=8), seed=4)
    first = engine.ask().copy()
    engine.tell(fake_results(np.zeros(5), 8, np.zeros(8)))
    twin.tell(fake_results(np.full(5, 3.0), 8, np.ones(8)))
    np.testing.assert_array_equal(engine.ask(), twin.ask())  # the results change nothing
    assert not np.array_equal(engine.ask(), first) and engine.generation == 1
    with pytest.raises(ValueError, match="random expects 5 results, got 4"):
        engine.tell(fake_results(np.zeros(4), 8, np.zeros(8)))


@pytest.mark.parametrize("engine_class", ENGINES.values(), ids=ENGINES)
def test_candidates_cannot_change_the_engine(engine_class):
    engine = engine_class(seed=3)
    candidates = engine.ask()
    with pytest.raises(ValueError, match="read-only"):
        candidates[0, 0, 0] = 2
    assert np.array_equal(engine.ask(), engine_class(seed=3).ask())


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
        (lambda: RandomSearchConfig(rules=0), "random.rules must be a positive integer"),
    ],
)
def test_bad_engine_parameters_are_refused(make, message):
    with pytest.raises(ValueError, match=message):
        make()
