"""Which results are re-evaluated, how a re-evaluation is judged, what is implausible; standard JSON."""

import dataclasses
import json
import math

import numpy as np
import pytest

from coordinator.evaluation.evaluate import IN_PROCESS, TrialSpec
from coordinator.evaluation.verify import Verifier, plausibility_error
from coordinator.evaluation.workers import WorkerTable, timed_out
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


def test_by_default_every_result_of_a_worker_is_re_evaluated(results):
    pool, _ = table_of("a", "b")
    verifier = Verifier(SPEC, pool)
    by = ["a"] * 20 + ["b"] * 20
    assert verifier.begin(40) == set(range(40))
    assert [i for i, _ in verifier.to_check(results, by, set())] == list(range(40))


def test_a_smaller_share_is_the_kept_results_and_a_draw_no_request_foretells(results):
    pool, _ = table_of("a")
    by = ["a"] * 40
    best = max(range(40), key=lambda i: results[i].fitness)
    samples = []
    for rng in (np.random.default_rng(1), np.random.default_rng(1), None, None):
        verifier = Verifier(SPEC, pool, share=0.05, probation=0, rng=rng)
        drawn = verifier.begin(40)
        sample = {i for i, _ in verifier.to_check(results, by, set())}
        assert len(drawn) == 2 and sample == drawn | {best}  # ceil(5 % of 40) at random, and the best
        assert dict(verifier.to_check(results, by, set()))[best] is True  # its trajectory is fetched
        samples.append(drawn)
    assert samples[0] == samples[1]  # a seeded generator draws the same share
    others = [Verifier(SPEC, pool, share=0.05).begin(40) for _ in range(8)]
    assert any(d != samples[0] for d in others)  # by default, the operating system's entropy


def test_trusted_workers_results_are_only_fetched_for_their_trajectories(results):
    pool, _ = table_of("local-0", "local-1")
    verifier = Verifier(SPEC, pool, trust=True)
    assert verifier.begin(40) == set() and verifier.begin(1) == set()
    by = ["local-0"] * 20 + ["local-1"] * 20
    best = max(range(40), key=lambda i: results[i].fitness)
    assert verifier.to_check(results, by, set()) == [(best, True)]  # fetched, not re-checked
    fetched = list(results)
    fetched[best] = dataclasses.replace(results[best], trajectory=np.zeros((5, 3)))
    assert verifier.to_check(fetched, by, set()) == []


def test_a_new_worker_is_on_probation_until_confirmed(results):
    pool, _ = table_of("a", "b")
    verifier = Verifier(SPEC, pool, share=0.0, probation=4)
    verifier.begin(40)
    by = ["a"] * 20 + ["b"] * 20
    first = {i for i, _ in verifier.to_check(results, by, set())}
    assert len(first & set(range(20))) >= 4 and len(first & set(range(20, 40))) >= 4
    for _ in range(4):
        pool.confirm("a")
    later = {i for i, _ in verifier.to_check(results, by, set())}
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


def test_a_second_session_announcing_a_live_id_is_another_worker_judged_on_its_own():
    pool, said = table_of("w1")
    other = f"ns/alive/worker/w1/sim/16/{PROTOCOL_VERSION}/elsewhere/zother123"
    pool.on_token(other, True)
    pool.on_token(other, True)
    assert pool.trusted() == ["w1", "w1@zother12"]
    assert said == [
        f"worker id w1 is announced by a second session ({other}): taking it as another worker, "
        "w1@zother12; each answers only for itself"
    ]
    assert pool.replied_by("w1", "zw1") and pool.replied_by("w1@zother12", "zother123")
    assert not pool.replied_by("w1", "zother123", quiet=True) and not pool.replied_by("w1@zother12", "zw1")
    pool.quarantine("w1@zother12", "its result for a candidate differs")
    assert pool.trusted() == ["w1"]  # the impostor's quarantine is not the worker's
    assert pool.on_token(other, False) is not None and pool.trusted() == ["w1"]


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


def test_the_checks_known_before_the_results_are_the_drawn_share_and_a_lone_candidate(results):
    table, _ = table_of("a", "b")
    verifier = Verifier(SPEC, table, share=0.1)
    known = verifier.begin(40)
    assert len(known) == 4
    assert known <= {i for i, _ in verifier.to_check(results, ["a"] * 40, set())}
    assert verifier.begin(1) == {0}
    assert Verifier(SPEC, table, share=0.0).begin(40) == set()


def test_a_resumed_run_judges_afresh_the_workers_quarantined_for_a_timeout():
    said: list[str] = []
    earlier = {"slow": timed_out(30.0), "liar": "its result for a candidate differs from this process's"}
    table = WorkerTable("ns", said.append, said.append, quarantined=earlier)
    assert table.quarantined == {"liar": earlier["liar"]}
    assert said == [
        "worker slow was quarantined by an earlier session (no reply within 30 s): judging it afresh"
    ]
