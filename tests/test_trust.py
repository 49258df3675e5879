"""A pool that a lying, broken or silent worker cannot corrupt or stall: real processes on loopback."""

import json
import math
import re

import numpy as np
import pytest

from coordinator.evaluation.dispatch import EvaluationError, ZenohEvaluator
from coordinator.evaluation.evaluate import InProcessEvaluator, TrialSpec
from coordinator.evaluation.publish import RunPublisher
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.protocol import PROTOCOL_VERSION, Request, decode_error, encode_request, eval_key, run_key
from shared.rules import random_rule_set
from shared.sim import Robot
from tests.conftest import wait_for_workers
from tests.helpers import CIRCLING, OPEN_MAZE, PITT1, animat, fitness_columns

pytestmark = pytest.mark.slow


def circling_request(n: int) -> Request:
    """n rule sets that circle for ever in an open maze, 10^6 steps each: seconds of work apiece."""
    rule_sets = np.stack([CIRCLING] * n)
    return Request(
        rule_sets, np.arange(n), OPEN_MAZE, None, Robot(), FuzzySystem(), 1_000_000, trajectories=False
    )


def strict_json(text: str):
    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def run(tmp_path, name, *args, check=True):
    return animat("evolve", *PITT1, "--quiet", "--out", tmp_path / name, *args, check=check, timeout=240)


def test_lying_and_nan_workers_are_quarantined_and_the_run_equals_in_process(
    tmp_path, router, namespace, workers, session, rogues
):
    workers(2)
    rogues("liar", "lie")
    rogues("nan", "nan")
    wait_for_workers(session, namespace, 4)
    proc = run(tmp_path, "zenoh", "--connect", router, "--namespace", namespace)
    run(tmp_path, "local", "--in-process")
    assert fitness_columns(tmp_path / "zenoh") == fitness_columns(tmp_path / "local")
    for name in ("best.json", "generations/0003.json"):
        zenoh_doc, local_doc = (strict_json((tmp_path / d / name).read_text()) for d in ("zenoh", "local"))
        assert zenoh_doc["trial"] == local_doc["trial"]
    best = (np.load(tmp_path / d / "best_trajectory.npy") for d in ("zenoh", "local"))
    np.testing.assert_array_equal(*best)
    assert "worker liar quarantined for this run: its result for a candidate differs" in proc.stderr
    assert "worker nan quarantined for this run: 3 faults (bad reply: non-finite fitness nan" in proc.stderr
    quarantined = [
        strict_json(line) for line in (tmp_path / "zenoh" / "quarantine.jsonl").read_text().splitlines()
    ]
    assert sorted(q["worker"] for q in quarantined) == ["liar", "nan"]
    for path in (tmp_path / "zenoh").rglob("*.json*"):  # standard JSON only (no NaN, Infinity)
        for line in path.read_text().splitlines() if path.suffix == ".jsonl" else [path.read_text()]:
            strict_json(line)


def test_liars_that_lie_rarely_only_on_good_candidates_or_only_later_change_nothing(
    tmp_path, router, namespace, workers, session, rogues
):
    """Every result is re-evaluated on another worker: whatever their ids sort as, the run beside
    these liars is the run in this process, and each liar that lied is caught."""
    workers(1)
    rogues("a-inflate", "inflate", "--share", "0.1")  # 10 % of its results, D × 1.05
    rogues("a-sabotage", "sabotage", "--above", "3.0")  # halves D of good candidates only
    rogues("z-turncoat", "lie", "--after", "30")  # honest for 30 results, then fitness × 1.5
    wait_for_workers(session, namespace, 4)
    proc = run(tmp_path, "zenoh", "--connect", router, "--namespace", namespace)
    run(tmp_path, "local", "--in-process")
    assert fitness_columns(tmp_path / "zenoh") == fitness_columns(tmp_path / "local")
    for name in ("best.json", "generations/0003.json"):
        zenoh_doc, local_doc = (strict_json((tmp_path / d / name).read_text()) for d in ("zenoh", "local"))
        assert zenoh_doc["trial"] == local_doc["trial"]
    quarantined = {strict_json(line)["worker"] for line in (tmp_path / "zenoh/quarantine.jsonl").open()}
    assert quarantined == {"a-inflate", "a-sabotage", "z-turncoat"}, proc.stderr


def test_a_client_flooding_the_workers_with_expensive_requests_neither_stops_nor_changes_a_run(
    tmp_path, router, namespace, workers, session
):
    """12 valid requests of 8 × 10^6 steps at each worker, from a client with no run: the run's queries
    are served first (the stranger's running request is cut short), no worker is quarantined."""
    procs = workers(2)
    long = encode_request(circling_request(8))
    flood = [
        session.get(eval_key(namespace, p.args[p.args.index("--id") + 1]), payload=long, timeout=600)
        for p in procs
        for _ in range(12)
    ]
    proc = run(tmp_path, "zenoh", "--connect", router, "--namespace", namespace)
    run(tmp_path, "local", "--in-process")
    assert fitness_columns(tmp_path / "zenoh") == fitness_columns(tmp_path / "local")
    assert "quarantined" not in proc.stderr and not (tmp_path / "zenoh/quarantine.jsonl").exists()
    for first in (flood[0], flood[12]):  # each worker's running stranger's request, cut short
        (reply,) = list(first)
        assert decode_error(reply.err.payload.to_bytes())[1] is True


def test_a_worker_loaded_by_another_run_is_rested_not_quarantined(
    tmp_path, router, namespace, workers, session
):
    """Another live run keeps both workers busy past this run's 1 s timeout: their status says so, so
    they rest and the run finishes on them, equal to the run in this process."""
    procs = workers(2)
    other = session.liveliness().declare_token(run_key(namespace, "other", "alive"))
    long = encode_request(circling_request(2))
    busy = [
        session.get(
            eval_key(namespace, p.args[p.args.index("--id") + 1]) + "?run=other", payload=long, timeout=600
        )
        for p in procs
    ]
    proc = run(tmp_path, "zenoh", "--connect", router, "--namespace", namespace, "--timeout", "1")
    run(tmp_path, "local", "--in-process")
    assert fitness_columns(tmp_path / "zenoh") == fitness_columns(tmp_path / "local")
    assert "it is loaded by other clients (running run other's request" in proc.stderr, proc.stderr
    assert "quarantined for this run" not in proc.stderr
    for replies in busy:  # the other run's requests were served, not cut short
        (reply,) = list(replies)
        assert reply.ok is not None
    other.undeclare()


def test_silent_worker_stalls_no_generation_and_is_dropped_at_its_first_timeout(
    tmp_path, router, namespace, workers, session, rogues
):
    workers(1)
    rogues("silent", "silent")
    wait_for_workers(session, namespace, 2)
    longer = ("--generations", "40")  # the run outlasts the timeout
    proc = run(
        tmp_path, "zenoh", "--connect", router, "--namespace", namespace, "--timeout", "2", "--json", *longer
    )
    run(tmp_path, "local", "--in-process", *longer)
    assert fitness_columns(tmp_path / "zenoh") == fitness_columns(tmp_path / "local")
    assert proc.stderr.count("worker silent quarantined for this run: no reply within 2 s") == 1
    times = [json.loads(line)["wall_time"] for line in proc.stdout.splitlines()]
    assert max(times) < 2, times  # its candidates went to the other worker: no generation waited 2 s


def test_bogus_tokens_do_not_abort_a_run(tmp_path, router, namespace, workers, session):
    tokens = [
        session.liveliness().declare_token(
            f"{namespace}/alive/worker/bogus{i}/sim/16/{PROTOCOL_VERSION}/x/{session.info.zid()}"
        )
        for i in range(3)
    ]
    workers(1)
    proc = run(tmp_path, "zenoh", "--connect", router, "--namespace", namespace)
    run(tmp_path, "local", "--in-process")
    assert fitness_columns(tmp_path / "zenoh") == fitness_columns(tmp_path / "local")
    for i in range(3):
        assert (
            f"worker bogus{i} quarantined for this run: 3 faults (a query ended without a reply"
            in proc.stderr
        )
    for token in tokens:
        token.undeclare()


def test_an_impersonating_worker_is_judged_apart_and_the_worker_keeps_its_work(
    tmp_path, router, namespace, workers, session, rogues
):
    """A second token for a live worker's id (another session's, which never answers) beside 2 honest
    workers: the run finishes without --wait-workers, equal to the run in this process; the
    impostor is named and quarantined on its own, the worker it impersonates keeps serving."""
    procs = workers(2)
    worker_id = procs[0].args[procs[0].args.index("--id") + 1]
    zid = str(session.info.zid())
    impostor = session.liveliness().declare_token(
        f"{namespace}/alive/worker/{worker_id}/sim/16/{PROTOCOL_VERSION}/elsewhere/{zid}"
    )
    proc = run(tmp_path, "zenoh", "--connect", router, "--namespace", namespace)
    run(tmp_path, "local", "--in-process")
    assert fitness_columns(tmp_path / "zenoh") == fitness_columns(tmp_path / "local")
    said = " ".join(proc.stderr.split())  # rich wraps lines at 80 columns
    packed = "".join(said.split())  # rich may fold the long token key anywhere
    second = re.search(
        rf"workerid{worker_id}isannouncedbyasecondsession\((\S+?)\):takingitasanotherworker,(\S+?);", packed
    )
    assert second, said
    # whichever token the coordinator saw first keeps the plain id
    impostor_name, real_name = (second[2], worker_id) if second[1].endswith(zid) else (worker_id, second[2])
    assert f"worker {real_name} quarantined" not in said
    served = {
        w for g in map(json.loads, (tmp_path / "zenoh/generations.jsonl").open()) for w in g["evaluated_by"]
    }
    assert real_name in served and impostor_name not in served
    impostor.undeclare()


def test_a_queryable_answering_on_every_workers_key_is_ignored_and_named(
    tmp_path, router, namespace, workers, session, rogues
):
    workers(2)
    impostors = [rogues(None, "honest"), rogues(None, "lie")]  # on NS/worker/*/eval, no token
    wait_for_workers(session, namespace, 2)
    proc = run(tmp_path, "zenoh", "--connect", router, "--namespace", namespace)  # no --wait-workers
    run(tmp_path, "local", "--in-process")
    assert fitness_columns(tmp_path / "zenoh") == fitness_columns(tmp_path / "local")
    said = " ".join(proc.stderr.split())
    for impostor in impostors:
        assert said.count(f"from session {impostor.zid}, which did not announce it") == 1, said
    assert "quarantined" not in said and "two sessions" not in said and "trusting neither" not in said


def test_the_evaluator_takes_only_the_announcing_sessions_replies(namespace, workers, session, rogues):
    workers(2)
    impostors = [rogues(None, "honest"), rogues(None, "lie")]
    wait_for_workers(session, namespace, 2)
    warned: list[str] = []
    maze = Maze.builtin("corridor")
    spec = TrialSpec(maze, None, Robot(), FuzzySystem(), 200)
    evaluator = ZenohEvaluator(session, spec, namespace, say=lambda m: None, warn=warned.append)
    here = InProcessEvaluator(spec)
    try:
        for generation in range(3):
            rule_sets = random_rule_set(np.random.default_rng(generation), 20, size=(12,))
            seeds = np.arange(12) + 100 * generation
            got = [(r.fitness, r.distance, r.steps) for r in evaluator.evaluate(rule_sets, seeds)]
            assert got == [(r.fitness, r.distance, r.steps) for r in here.evaluate(rule_sets, seeds)]
            assert set(evaluator.served_by) <= set(evaluator.workers) | {"in-process"}
        assert len(evaluator.table.trusted()) == 2 and not evaluator.table.quarantined
    finally:
        evaluator.close()
    named = [w for w in warned if "which did not announce it" in w]
    assert sorted(w.split("from session ")[1].split(",")[0] for w in named) == sorted(
        i.zid for i in impostors
    )
    assert len(named) == len(warned), warned


def test_a_candidate_fails_the_run_only_if_invalid_in_this_process_too(namespace, workers, session):
    workers(1)
    maze = Maze.builtin("corridor")
    spec = TrialSpec(maze, None, Robot(), FuzzySystem(), 200)
    rule_sets = random_rule_set(np.random.default_rng(0), 20, size=(3,))
    rule_sets[1, 0, 0] = 9  # MF id out of range
    evaluator = ZenohEvaluator(session, spec, namespace, wait_workers=30)
    try:
        with pytest.raises(EvaluationError, match="candidate 1 failed on every worker and in this process"):
            evaluator.evaluate(rule_sets, np.arange(3))
        rule_sets[1, 0, 0] = 1
        results = evaluator.evaluate(rule_sets, np.arange(3))
        assert all(math.isfinite(r.fitness) for r in results)
    finally:
        evaluator.close()


def test_animat_workers_shows_which_live_run_quarantined_a_worker(router, namespace, workers, session):
    (proc,) = workers(1)
    worker_id = proc.args[proc.args.index("--id") + 1]
    publisher = RunPublisher(session, namespace, "run7", {"algorithm": "pitt1"})
    publisher.quarantined[worker_id] = "its result for a candidate differs from this process's"
    try:
        out = animat("workers", "--connect", router, "--namespace", namespace).stdout
        assert f"{worker_id}: quarantined by run run7: its result for a candidate differs" in out
        (listed,) = [
            json.loads(line)
            for line in animat(
                "workers", "--connect", router, "--namespace", namespace, "--json"
            ).stdout.splitlines()
        ]
        assert listed["quarantined"] == {"run7": publisher.quarantined[worker_id]}
    finally:
        publisher.close()
