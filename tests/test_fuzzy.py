import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.fuzzy import FuzzyController, FuzzySystem
from shared.rules import random_rule_set
from tests import reference

SYSTEM = FuzzySystem()


def test_input_memberships_sum_to_one_and_match_spec():
    d = np.linspace(-1.0, 6.0, 701)
    mu = SYSTEM.input_memberships(d)
    assert mu.shape == (701, 3)
    np.testing.assert_allclose(mu.sum(axis=-1), 1.0, atol=1e-12)
    expected = np.array([[reference.input_mf(v, k) for k in (1, 2, 3)] for v in d])
    np.testing.assert_allclose(mu, expected, atol=1e-12)


@pytest.mark.parametrize("k", range(1, 18))
def test_single_fully_fired_rule_gives_its_mf_centre(k):
    w = np.zeros(17)
    w[k - 1] = 1.0
    centre = -math.pi + (k - 1) * math.pi / 8
    if k == 1:  # shoulders: the centroid of a half triangle lies a third of the way in
        centre += math.pi / 24
    elif k == 17:
        centre -= math.pi / 24
    assert SYSTEM.centroid(w) == pytest.approx(centre, abs=1e-12)


def test_no_taking_part_rule_steers_straight_ahead():
    ctl = FuzzyController([[1, 1, 1, 1, 1, 17]])
    far = np.full(5, 5.0)  # MF1 of every sensor is 0 at 5 m
    assert ctl.strengths(far)[0] == 0.0
    assert ctl.steer(far) == 0.0
    ctl = FuzzyController([[3, 3, 3, 3, 3, 17]])
    weak = np.full(5, 2.6)  # MF3 is 0.04 at 2.6 m: strength 0.04^5, far below the cut-off
    assert 0 < ctl.strengths(weak)[0] < 0.01
    assert ctl.steer(weak) == 0.0


def test_rules_below_cutoff_do_not_change_steering():
    rng = np.random.default_rng(5)
    d = np.array([0.5, 2.0, 4.0, 1.0, 3.0])
    base = random_rule_set(rng, 20)
    ctl = FuzzyController(base)
    candidates = random_rule_set(rng, 400)
    strengths = FuzzyController(candidates).strengths(d)
    extra = candidates[(strengths > 0) & (strengths < 0.01)]
    assert len(extra) > 0
    widened = FuzzyController(np.concatenate([base, extra]))
    assert widened.steer(d) == ctl.steer(d)


def test_firing_strength_is_product_of_memberships():
    ctl = FuzzyController([[1, 2, 3, 2, 1, 9]])
    d = np.array([1.0, 2.0, 3.0, 2.5, 0.0])
    expected = 0.6 * 0.8 * 0.2 * 1.0 * 1.0
    assert ctl.strengths(d)[0] == pytest.approx(expected)


def test_controller_matches_slow_reference_on_random_rule_sets():
    rng = np.random.default_rng(2024)
    checked = 0
    for _ in range(300):
        rules = random_rule_set(rng, int(rng.integers(1, 60)))
        d = rng.uniform(-0.5, 5.5, size=5)
        got = float(FuzzyController(rules).steer(d))
        assert got == pytest.approx(reference.steer(rules, d), abs=1e-3)
        checked += got != 0.0
    assert checked > 100  # most cases steer, so the comparison is not of zeros


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0.0, 1.0), min_size=17, max_size=17),
)
def test_centroid_lies_within_output_range(strengths):
    theta = SYSTEM.centroid(np.array(strengths))
    assert -math.pi <= theta <= math.pi


def test_steer_shapes_follow_leading_axes():
    ctl = FuzzyController(random_rule_set(np.random.default_rng(0), 7))
    d = np.random.default_rng(1).uniform(0, 5, (4, 3, 5))
    assert ctl.strengths(d).shape == (4, 3, 7)
    theta = ctl.steer(d)
    assert theta.shape == (4, 3)
    np.testing.assert_array_equal(theta[2, 1], ctl.steer(d[2, 1]))


@pytest.mark.parametrize(
    "rules, message",
    [
        ([[1, 1, 4, 1, 1, 1]], "rule 0, field left90: MF id 4 out of range 1..3"),
        ([[1, 1, 1, 1, 1, 1], [1, 1, 1, 1, 1, 18]], "rule 1, field out: MF id 18 out of range 1..17"),
        ([[0, 1, 1, 1, 1, 1]], "rule 0, field front: MF id 0 out of range 1..3"),
        ([[1, 1, 1, 1, 1]], "shape (R, 6)"),
        ([[1.0, 1, 1, 1, 1, 1]], "integer MF ids"),
    ],
)
def test_bad_rules_raise_clear_errors(rules, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        FuzzyController(np.array(rules))


def test_fuzzy_system_parameters_are_validated():
    with pytest.raises(ValueError, match="cutoff"):
        FuzzySystem(cutoff=1.5)
    with pytest.raises(ValueError, match="increasing"):
        FuzzySystem(input_centres=(0.0, 3.0, 2.0))
    wide = FuzzySystem(input_centres=(0.0, 1.0, 2.0, 5.0))
    ctl = FuzzyController([[4, 4, 4, 4, 4, 13]], system=wide)
    assert ctl.steer(np.full(5, 5.0)) == pytest.approx(math.pi / 2)
