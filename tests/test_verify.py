"""Which results are re-evaluated, how a re-evaluation is judged, what is implausible; standard JSON."""

import dataclasses
import json
import math

import numpy as np
import pytest

from coordinator.evaluation.evaluate import IN_PROCESS, TrialSpec
from coordinator.evaluation.verify import Verifier, plausibility_error, verification_sample
from coordinator.evaluation.workers import WorkerTable
from coordinator.runs.rundir import RunDirectory
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.protocol import PROTOCOL_VERSION, WorkerInfo
from shared.rules import random_rule_set
from shared.sim import Robot, run_trials

MAZE = Maze.builtin("corridor")
SPEC = TrialSpec(MAZE, None, Robot(), FuzzySystem(), 300)


@pytest.fixture(scope="module")
def results():
    rule_sets = random_rule_set(np.random.default_rng(3), 20, size=(40,))
    return run_trials(rule_sets, MAZE, seeds=np.arange(40), max_steps=300, record_trajectory=False)


def table_of(*worker_ids: str) -> tuple[WorkerTable, list[str]]:
    said: list[str] = []
    table = WorkerTable("ns", said.append, said.append)
    for wid in worker_ids:
        table.announce(
            f"ns/alive/worker/{wid}/sim/16/{PROTOCOL_VERSION}/h/z{wid}",
            WorkerInfo(wid, "sim", 16, PROTOCOL_VERSION, "h", session=f"z{wid}"),
        )
    return table, said


def test_the_sample_holds_the_best_and_a_seeded_share(results):
    seeds = np.arange(100, 140)
    sample = verification_sample(results, seeds, SPEC, 0.05, set())
    best = max(range(40), key=lambda i: results[i].fitness)
    assert best in sample and 2 <= len(sample) <= 3  # the best and ceil(5 % of 40) = 2 at random
    assert sample == verification_sample(results, seeds, SPEC, 0.05, set())
    others = [verification_sample(results, seeds + k, SPEC, 0.05, set()) for k in range(1, 6)]
    assert any(s != sample for s in others)  # another generation, another sample
    assert len(verification_sample(results, seeds, SPEC, 0.5, {0, 1})) >= 20


def test_a_new_worker_is_on_probation_until_confirmed(results):
    pool, _ = table_of("a", "b")
    verifier = Verifier(SPEC, pool, share=0.0, probation=4)
    by = ["a"] * 20 + ["b"] * 20
    first = {i for i, _ in verifier.to_check(results, by, np.arange(40), set())}
    assert len(first & set(range(20))) >= 4 and len(first & set(range(20, 40))) >= 4
    for _ in range(4):
        pool.confirm("a")
    later = {i for i, _ in verifier.to_check(results, by, np.arange(40), set())}
    assert len(later & set(range(20))) <= 1  # at most a's best, if it is the generation's


def test_a_lie_is_decided_in_process_and_quarantines_the_liar(results):
    pool, said = table_of("honest", "liar")
    quarantined = []
    pool.on_quarantine = lambda wid, reason: quarantined.append(wid)
    verifier = Verifier(SPEC, pool)
    truth = results[0]
    lie = dataclasses.replace(truth, fitness=truth.fitness * 1.5)
    for original, check in (((lie, "liar"), (truth, "honest")), ((truth, "honest"), (lie, "liar"))):
        kept, by, wrong = verifier.judge(original, check, lambda: truth)
        assert (kept, by, wrong) == (truth, IN_PROCESS, {"liar"})
    assert quarantined == ["liar"] and "worker liar quarantined for this run" in said[-1]
    assert pool.trusted() == ["honest"]
    kept, by, wrong = verifier.judge((truth, "honest"), (truth, "other"), lambda: pytest.fail("no need"))
    assert (by, wrong) == ("honest", set()) and pool.confirmed["honest"] == 1


def test_implausible_results_are_named(results):
    r = results[0]
    assert plausibility_error(r, SPEC, 20) is None
    cases = {
        "non-finite fitness nan": dataclasses.replace(r, fitness=math.nan),
        "non-finite fitness": dataclasses.replace(r, distance=math.inf),
        "outside 0..": dataclasses.replace(r, distance=MAZE.diagonal * 1.01),
        "steps 301 outside 1..300": dataclasses.replace(r, steps=301),
        "activity must be 20 finite numbers": dataclasses.replace(r, activity=np.full(20, np.nan)),
    }
    for message, bad in cases.items():
        assert message in plausibility_error(bad, SPEC, 20)
    assert "activity must be 21" in plausibility_error(r, SPEC, 21)


def test_an_id_announced_twice_is_trusted_under_neither_until_one_leaves():
    pool, said = table_of("w1")
    assert pool.trusted() == ["w1"]
    other = f"ns/alive/worker/w1/sim/16/{PROTOCOL_VERSION}/elsewhere/zother"
    pool.on_token(other, True)
    assert pool.trusted() == [] and "worker id w1 is announced twice" in said[-1]
    pool.on_token(other, False)
    assert pool.trusted() == ["w1"] and "announced once again" in said[-1]


def test_only_the_announcing_session_answers_for_a_worker():
    pool, said = table_of("w1", "w2")
    assert pool.replied_by("w1", "zw1") and pool.replied_by("w2", "zw2")
    assert not pool.replied_by("w1", "zw2")  # w2's session is not w1's
    assert not pool.replied_by("w1", "zimpostor") and not pool.replied_by("w2", "zimpostor")
    assert not pool.replied_by("w1", None)
    assert not pool.replied_by("w1", "zrouter", quiet=True)  # zenoh's own Timeout, from a router
    assert said == [
        "ignoring a reply to worker w1 from session zw2, which did not announce it",
        "ignoring a reply to worker w1 from session zimpostor, which did not announce it",
        "ignoring a reply to worker w1 naming no session",
    ]  # each session named once
    assert pool.trusted() == ["w1", "w2"] and not pool.faults and not pool.quarantined
    assert not pool.replied_by("gone", "zw1")


def test_run_files_refuse_non_standard_json(tmp_path):
    run = RunDirectory(tmp_path / "run")
    run.create({"x": 1})
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        run.append_record({"generation": 0, "best": math.nan})
    run.append_quarantine("w1", "lied", 3)
    assert run.quarantined() == {"w1": "lied"}
    json.loads((tmp_path / "run" / "quarantine.jsonl").read_text(), parse_constant=pytest.fail)


def test_credit_a_run_did_not_ask_for_is_implausible(results):
    no_credit = dataclasses.replace(SPEC, credit=False)
    r = results[0]
    assert plausibility_error(r, SPEC, 20) is None
    assert plausibility_error(r, no_credit, 20) == "per-rule credit the run did not ask for"
    bare = dataclasses.replace(
        r, progress=np.zeros(0), blame=np.zeros(0), uncovered=np.zeros((0, 5), np.int64)
    )
    assert plausibility_error(bare, no_credit, 20) is None
    assert plausibility_error(bare, SPEC, 20) == "progress must be 20 finite numbers"


def test_the_checks_known_before_the_results_are_the_random_share_and_a_lone_candidate(results):
    table, _ = table_of("a", "b")
    verifier = Verifier(SPEC, table, share=0.1)
    seeds = np.arange(40) + 7
    known = verifier.known_before(40, seeds)
    assert len(known) == 4 and known <= verification_sample(results, seeds, SPEC, 0.1, set())
    assert verifier.known_before(1, seeds[:1]) == {0}
    assert Verifier(SPEC, table, share=0.0).known_before(40, seeds) == set()
