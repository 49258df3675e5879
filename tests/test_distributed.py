"""Distributed evaluation with real processes and real zenoh on loopback (no mocks)."""

import json
import os
import signal
import subprocess
import time

import msgpack
import numpy as np
import pytest

from coordinator.engines.registry import ENGINES
from coordinator.evaluation.launch import stop_processes
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.protocol import (
    PROTOCOL_VERSION,
    Request,
    decode_error,
    decode_reply,
    encode_request,
    eval_key,
    info_key,
)
from shared.rules import random_rule_set
from shared.sim import Robot, run_trials
from tests.helpers import CIRCLING, OPEN_MAZE, PITT1, animat, fitness_columns, spawn

MICH1 = ["--algorithm", "mich1", "--maze", "corridor", "--seed", "12", "--generations", "8"]


def in_process(tmp_path, args, name):
    animat("evolve", *args, "--in-process", "--quiet", "--out", tmp_path / name)
    return fitness_columns(tmp_path / name)


def over_zenoh(tmp_path, router, namespace, args, name, *extra):
    animat(
        "evolve",
        *args,
        "--connect",
        router,
        "--namespace",
        namespace,
        "--wait-workers",
        "60",
        "--quiet",
        "--out",
        tmp_path / name,
        *extra,
    )
    return fitness_columns(tmp_path / name)


ENGINE_RUNS = {"pitt1": PITT1, "mich1": MICH1}
"""The run each engine is tested with on workers; any other registered engine: a short corridor run."""


@pytest.mark.slow  # multi-process (the quick loop has none)
@pytest.mark.parametrize("name", ENGINES)
def test_router_and_two_workers_equal_in_process(tmp_path, router, namespace, workers, name):
    args = ENGINE_RUNS.get(
        name, ["--algorithm", name, "--maze", "corridor", "--seed", "12", "--generations", "3"]
    )
    workers(2)
    assert over_zenoh(tmp_path, router, namespace, args, "zenoh") == in_process(tmp_path, args, "local")


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_one_and_three_workers_give_identical_results(tmp_path, router, namespace, workers):
    reference = in_process(tmp_path, PITT1, "local")
    first = workers(1)
    assert over_zenoh(tmp_path, router, namespace, PITT1, "one", "--batch-size", "3") == reference
    workers(2)
    assert over_zenoh(tmp_path, router, namespace, PITT1, "three", "--batch-size", "3") == reference
    assert first[0].poll() is None


def worker_info(session, namespace, worker_id):
    replies = [r for r in session.get(info_key(namespace, worker_id), timeout=5) if r.ok]
    return msgpack.unpackb(replies[0].ok.payload.to_bytes())


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["kill", "term"])
def test_stopped_worker_mid_run_and_late_joiner(tmp_path, router, namespace, workers, session, sig):
    args = [
        "--algorithm",
        "pitt1",
        "--maze",
        "warehouse",
        "--start",
        "closed",
        "--seed",
        "13",
        "--generations",
        "40",
    ]
    reference = in_process(tmp_path, args, "local")
    victim, survivor = workers(2)
    coordinator = spawn(
        "evolve",
        *args,
        "--connect",
        router,
        "--namespace",
        namespace,
        "--batch-size",
        "2",
        "--wait-workers",
        "60",
        "--json",
        "--out",
        tmp_path / "zenoh",
    )
    for _ in range(3):
        assert coordinator.stdout.readline(), coordinator.stderr.read()
    victim.send_signal(sig)
    assert victim.wait(timeout=60) == (0 if sig == signal.SIGTERM else -signal.SIGKILL)
    (late,) = workers(1, wait=False)
    for _ in range(5):
        assert coordinator.stdout.readline(), coordinator.stderr.read()
    _, err = coordinator.communicate(timeout=300)
    assert coordinator.returncode == 0, err
    assert fitness_columns(tmp_path / "zenoh") == reference
    late_id = late.args[late.args.index("--id") + 1]
    assert worker_info(session, namespace, late_id)["evaluations"] > 0, "the late joiner got no work"


@pytest.mark.slow
def test_frozen_worker_is_dropped_at_lease_expiry(tmp_path, router, namespace, workers):
    args = [
        "--algorithm",
        "pitt1",
        "--maze",
        "warehouse",
        "--start",
        "closed",
        "--seed",
        "14",
        "--generations",
        "60",
    ]
    reference = in_process(tmp_path, args, "local")
    frozen, _ = workers(2)
    coordinator = spawn(
        "evolve",
        *args,
        "--connect",
        router,
        "--namespace",
        namespace,
        "--batch-size",
        "2",
        "--json",
        "--out",
        tmp_path / "zenoh",
    )
    for _ in range(2):
        assert coordinator.stdout.readline(), coordinator.stderr.read()
    frozen.send_signal(signal.SIGSTOP)
    try:
        _, err = coordinator.communicate(timeout=300)
    finally:
        frozen.send_signal(signal.SIGCONT)
    assert coordinator.returncode == 0, err
    assert fitness_columns(tmp_path / "zenoh") == reference


def query(session, namespace, worker_id, payload: bytes):
    replies = list(session.get(eval_key(namespace, worker_id), payload=payload, timeout=30))
    assert len(replies) == 1
    return replies[0]


def good_request(rule_sets) -> Request:
    return Request(
        rule_sets=rule_sets,
        seeds=np.arange(len(rule_sets)),
        maze=Maze.builtin("corridor"),
        start=None,
        robot=Robot(),
        fuzzy=FuzzySystem(),
        max_steps=500,
    )


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_bad_requests_get_error_replies_and_the_worker_keeps_serving(namespace, workers, session):
    (proc,) = workers(1)
    worker_id = proc.args[proc.args.index("--id") + 1]
    rule_sets = random_rule_set(np.random.default_rng(0), 50, size=(3,))
    good = encode_request(good_request(rule_sets))
    expected = run_trials(rule_sets, Maze.builtin("corridor"), seeds=np.arange(3), max_steps=500)

    doc = msgpack.unpackb(good)
    wrong_version = msgpack.packb({**doc, "protocol": PROTOCOL_VERSION + 98})
    missing = msgpack.packb({k: v for k, v in doc.items() if k != "maze"})
    bad_maze = msgpack.packb({**doc, "maze": {**doc["maze"], "obstacles": [[3, 3, 9, 9]]}})
    cases = [
        (b"\xc1garbage\x00\xff", "not valid msgpack"),
        (wrong_version, f"protocol version {PROTOCOL_VERSION + 98} not supported"),
        (missing, "missing field 'maze'"),
        (bad_maze, "obstacle 0 [3.0, 3.0, 9.0, 9.0] lies outside"),
        (b"\x00" * (10 * 1024 * 1024), "exceeds the limit"),
    ]
    for payload, message in cases:
        reply = query(session, namespace, worker_id, payload)
        assert reply.err is not None, message
        assert message in decode_error(reply.err.payload.to_bytes())[0]
        ok = query(session, namespace, worker_id, good)
        outcomes = decode_reply(ok.ok.payload.to_bytes(), 3)
        assert [o.distance for o in outcomes] == [r.distance for r in expected]
        np.testing.assert_array_equal(outcomes[1].trajectory, expected[1].trajectory)

    out_of_range = rule_sets.copy()
    out_of_range[1, 4, 2] = 9
    reply = query(session, namespace, worker_id, encode_request(good_request(out_of_range)))
    outcomes = decode_reply(reply.ok.payload.to_bytes(), 3)
    assert outcomes[1] == "invalid rule set: rule 4, field left90: MF id 9 out of range 1..3"
    assert outcomes[0].distance == expected[0].distance and outcomes[2].distance == expected[2].distance
    assert proc.poll() is None
    info = worker_info(session, namespace, worker_id)
    assert info["errors"] == len(cases) and info["kind"] == "sim"


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_workers_refusing_every_request_are_quarantined(tmp_path, router, namespace, workers):
    first, second = workers(2, "--max-request-bytes", "100")
    ids = sorted(p.args[p.args.index("--id") + 1] for p in (first, second))
    proc = animat(
        "evolve",
        *PITT1,
        "--connect",
        router,
        "--namespace",
        namespace,
        "--wait-workers",
        "3",
        "--out",
        tmp_path / "x",
        check=False,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert "no worker joined within 3 s (quarantined: " in proc.stderr
    for worker_id in ids:  # every worker is named with its error
        assert f"worker {worker_id} quarantined for this run: 3 faults" in proc.stderr
    assert "exceeds the limit of 100 bytes" in proc.stderr
    quarantine = [json.loads(line) for line in (tmp_path / "x" / "quarantine.jsonl").read_text().splitlines()]
    assert sorted(q["worker"] for q in quarantine) == ids


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_workers_command_lists_live_workers(router, namespace, workers):
    workers(2, "--capacity", "5")
    out = animat("workers", "--connect", router, "--namespace", namespace, "--json").stdout
    listed = [json.loads(line) for line in out.splitlines()]
    assert len(listed) == 2
    assert {w["kind"] for w in listed} == {"sim"} and {w["capacity"] for w in listed} == {5}
    assert all(w["protocol"] == PROTOCOL_VERSION and w["host"] for w in listed)


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_a_second_worker_with_a_taken_id_is_refused(router, namespace, workers, session):
    (first,) = workers(1)
    worker_id = first.args[first.args.index("--id") + 1]
    second = animat("worker", "--connect", router, "--namespace", namespace, "--id", worker_id, check=False)
    assert second.returncode == 2
    assert second.stderr.strip().splitlines()[-1] == (
        f"animat: error: worker id {worker_id!r} is already in use in namespace {namespace!r} "
        f"(on {worker_info(session, namespace, worker_id)['host']})"
    )
    assert first.poll() is None and worker_info(session, namespace, worker_id)["errors"] == 0


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_generation_records_are_published_on_the_run_key(tmp_path, router, namespace, workers, session):
    workers(1)
    received = []
    sub = session.declare_subscriber(f"{namespace}/run/*/generation", lambda s: received.append(s))
    over_zenoh(tmp_path, router, namespace, PITT1, "published")
    sub.undeclare()
    records = [json.loads(s.payload.to_bytes()) for s in received]
    assert [r["generation"] for r in records] == [0, 1, 2, 3]
    assert str(received[0].key_expr) == f"{namespace}/run/published/generation"


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_sigterm_mid_request_stops_the_worker_at_once_with_retryable_replies(namespace, workers, session):
    (proc,) = workers(1)
    worker_id = proc.args[proc.args.index("--id") + 1]
    long = good_request(np.stack([CIRCLING] * 8))
    long.maze, long.max_steps, long.trajectories = OPEN_MAZE, 1_000_000, False  # minutes of work
    first = session.get(eval_key(namespace, worker_id), payload=encode_request(long), timeout=120)
    while not worker_info(session, namespace, worker_id)["busy"]:
        pass
    queued = session.get(
        eval_key(namespace, worker_id), payload=encode_request(good_request(CIRCLING[None])), timeout=120
    )
    while worker_info(session, namespace, worker_id)["queued"] < 1:
        pass
    signalled = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    for replies in (first, queued):  # neither could finish within the stop's grace: both go elsewhere
        (reply,) = list(replies)
        assert decode_error(reply.err.payload.to_bytes()) == (f"worker {worker_id} is shutting down", True)
    assert proc.wait(timeout=60) == 0
    assert time.monotonic() - signalled < 10  # benchmarks/limits.py measures it: well under 1 s
    assert not [r for r in session.liveliness().get(f"{namespace}/alive/**", timeout=1) if r.ok]


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_no_worker_fails_after_wait_workers(tmp_path, router, namespace):
    proc = animat(
        "evolve",
        *PITT1,
        "--connect",
        router,
        "--namespace",
        namespace,
        "--wait-workers",
        "3",
        "--out",
        tmp_path / "none",
        check=False,
    )
    assert proc.returncode == 2 and "no worker joined within 3 s" in proc.stderr
    assert "waiting for one to join" in proc.stderr


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_embedded_default_runs_local_workers_over_zenoh(tmp_path):
    args = ["--algorithm", "pitt1", "--maze", "corridor", "--generations", "3"]
    proc = animat("evolve", *args, "--workers", "2", "--out", tmp_path / "embedded")
    assert "started 2 local worker processes on unixsock-stream/" in proc.stderr
    assert "joined" not in proc.stderr  # local workers keep quiet: the coordinator speaks for them
    assert fitness_columns(tmp_path / "embedded") == in_process(tmp_path, args, "local")


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_worker_waiting_for_a_router_stops_on_sigterm():
    from coordinator.evaluation.launch import free_loopback_port

    proc = spawn("worker", "--connect", f"tcp/127.0.0.1:{free_loopback_port()}")  # no router there
    try:
        assert "waiting for a zenoh router" in proc.stderr.readline()  # its handlers are in place
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        stop_processes([proc])


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_local_workers_exit_when_the_coordinator_dies(tmp_path):
    coordinator = spawn(
        "evolve",
        "--maze",
        "warehouse",
        "--generations",
        "500",
        "--workers",
        "1",
        "--json",
        "--out",
        tmp_path / "run",
    )
    try:
        assert coordinator.stdout.readline(), coordinator.stderr.read()
        children = subprocess.run(["pgrep", "-P", str(coordinator.pid)], capture_output=True, text=True)
        pids = [int(p) for p in children.stdout.split()]
        assert pids, "no local worker found"
        coordinator.send_signal(signal.SIGKILL)
        coordinator.wait()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and any(
            os.path.exists(f"/proc/{p}") and not _zombie(p) for p in pids
        ):
            time.sleep(0.2)
        assert not any(os.path.exists(f"/proc/{p}") and not _zombie(p) for p in pids), "a worker outlived it"
    finally:
        stop_processes([coordinator])


def _zombie(pid: int) -> bool:
    try:
        return open(f"/proc/{pid}/stat").read().split(")")[1].split()[0] == "Z"
    except OSError:
        return False
