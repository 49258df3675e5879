"""Stragglers: a slow but honest worker's candidates go to faster workers, and it holds up no
generation more than once (docs/protocol.md §7); multi-process tests on loopback, no mocks."""

import json
import statistics
import time

import numpy as np
import pytest

from coordinator.evaluation.dispatch import ZenohEvaluator
from coordinator.evaluation.evaluate import InProcessEvaluator, TrialSpec
from coordinator.evaluation.stragglers import Pace
from coordinator.evaluation.verify import same_trial
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.rules import random_rule_set
from shared.sim import Robot
from tests.conftest import wait_for_workers
from tests.helpers import PITT1, animat, fitness_columns


def test_a_query_is_overdue_after_three_times_the_pools_median_for_its_size():
    pace = Pace(factor=3.0, floor=0.2)
    assert pace.limit(10) is None  # before any reply nothing is overdue
    for seconds in (0.1, 0.1, 0.12, 30.0):  # queries of 10 candidates; one straggler moves no median
        pace.record(10, seconds)
    assert pace.typical(10) == pytest.approx(0.11)
    assert pace.limit(10) == pytest.approx(0.33)
    assert pace.limit(20) == pytest.approx(0.66)  # per candidate: a larger query may take longer
    assert pace.limit(1) == 0.2  # never sooner than the floor


def test_the_pools_median_is_over_its_latest_queries_only():
    pace = Pace(samples=3)
    for seconds in (100.0, 100.0, 100.0, 1.0, 1.0, 1.0):
        pace.record(1, seconds)
    assert pace.typical(1) == 1.0


def test_a_slow_worker_stays_slow_for_a_while_longer_each_time_and_is_named_once():
    pace = Pace(slow_for=30.0)
    assert not pace.slow("s1", now=100.0)
    pace.mark_slow("s1", now=100.0)
    pace.mark_slow("s1", now=101.0)  # its other query: slow already, for no longer
    assert pace.slow("s1", now=129.0) and not pace.slow("s1", now=130.5)
    pace.mark_slow("s1", now=131.0)  # slow again later: for twice as long
    assert pace.slow("s1", now=190.0) and not pace.slow("s1", now=191.5)
    assert not pace.slow("f1", now=150.0)
    pace.mark_slow("s1", now=200.0)
    pace.forgive("s1")  # its overdue query was answered soon after all
    assert not pace.slow("s1", now=200.5)
    pace.mark_slow("s1", now=300.0)
    assert not pace.slow("s1", now=330.5)  # 30 s again
    assert pace.name("s1") and not pace.name("s1")  # said once


def evolve(tmp_path, name, *args):
    """(wall time of each generation in s, stderr on one line) of a Pitt1 run."""
    proc = animat(
        "evolve", *PITT1, "--generations", "10", "--json", "--out", tmp_path / name, *args, timeout=240
    )
    times = [json.loads(line)["wall_time"] for line in proc.stdout.splitlines()]
    return times, " ".join(proc.stderr.split())


@pytest.mark.slow
def test_an_8s_late_worker_at_most_doubles_generation_time_and_changes_no_result(
    tmp_path, router, namespace, workers, session, rogues
):
    workers(2)
    without, _ = evolve(tmp_path, "two", "--connect", router, "--namespace", namespace)
    rogues("late", "late", "--delay", "8")
    wait_for_workers(session, namespace, 3)
    beside, said = evolve(tmp_path, "three", "--connect", router, "--namespace", namespace)
    evolve(tmp_path, "local", "--in-process")
    assert fitness_columns(tmp_path / "three") == fitness_columns(tmp_path / "local")
    assert fitness_columns(tmp_path / "two") == fitness_columns(tmp_path / "local")
    assert said.count("worker late is slow (no reply in ") == 1, said
    assert "its candidates go to other workers" in said
    assert "quarantined" not in said and not (tmp_path / "three" / "quarantine.jsonl").exists()
    # unfixed, every generation waits for the late worker (8 s or more, 100 times one without it);
    # now only the first, until its query is overdue (0.2 s), and the others take as long as without it
    times = f"beside the late worker {beside} s, without it {without} s"
    assert statistics.median(beside) < 2 * statistics.median(without), times
    assert max(beside) < 2.0, times


def spec() -> TrialSpec:
    return TrialSpec(Maze.builtin("corridor"), None, Robot(), FuzzySystem(), 200)


def generation(evaluator: ZenohEvaluator, number: int, n: int = 12) -> list[str]:
    """Evaluates a generation, checks it equals this process's results; returns who served each."""
    rule_sets = random_rule_set(np.random.default_rng(number), 20, size=(n,))
    seeds = np.arange(n) + 1000 * number
    results = evaluator.evaluate(rule_sets, seeds)
    expected = InProcessEvaluator(evaluator.spec).evaluate(rule_sets, seeds)
    assert all(same_trial(a, b) for a, b in zip(results, expected, strict=True))
    return evaluator.served_by


@pytest.mark.slow
def test_a_late_correct_reply_is_no_fault_and_a_slow_worker_gets_no_more_work(
    namespace, workers, session, rogues
):
    workers(1)
    rogues("late", "late", "--delay", "2")
    wait_for_workers(session, namespace, 2)
    said: list[str] = []
    evaluator = ZenohEvaluator(session, spec(), namespace, wait_workers=30, say=said.append)
    try:
        evaluator.pump(1.0)
        assert len(evaluator.workers) == 2
        started = time.monotonic()
        assert "late" not in generation(evaluator, 0)
        assert time.monotonic() - started < 2.0  # it did not wait for the late worker's replies
        time.sleep(4.5)  # its two late (correct) replies come in, taken in during the next generation
        for number in (1, 2):
            assert "late" not in generation(evaluator, number)
        slow = [s for s in said if " slow " in s]
        assert len(slow) == 1 and slow[0].startswith("worker late is slow (no reply in "), said
        assert not evaluator.table.faults.get("late") and "late" not in evaluator.table.quarantined
    finally:
        evaluator.close()


@pytest.mark.slow
def test_an_overtaken_query_still_quarantines_its_worker_at_its_timeout(namespace, workers, session, rogues):
    workers(1)
    rogues("silent", "silent")
    wait_for_workers(session, namespace, 2)
    warned: list[str] = []
    evaluator = ZenohEvaluator(session, spec(), namespace, timeout=2.0, wait_workers=30, warn=warned.append)
    try:
        evaluator.pump(1.0)
        assert len(evaluator.workers) == 2
        generation(evaluator, 0)
        assert not evaluator.table.quarantined  # its candidates were re-sent: no wait for its timeout
        time.sleep(2.5)
        generation(evaluator, 1)  # the timeouts come in, and the worker is asked what it is doing
        evaluator.pump(1.0)
        why = "no reply within 2 s, and its status says it is still running this run's query"
        assert evaluator.table.quarantined == {"silent": why}
        assert warned == [f"worker silent quarantined for this run: {why}"]
    finally:
        evaluator.close()
