"""Routing by worker kind (--evaluate-on), with real processes and real zenoh on loopback."""

from __future__ import annotations

import subprocess
import sys

import msgpack
import pytest

from coordinator.evaluation.launch import stop_processes
from shared.protocol import info_key
from tests.conftest import wait_for_workers
from tests.helpers import animat, fitness_columns

MICH1 = ["--algorithm", "mich1", "--maze", "corridor", "--seed", "3", "--generations", "4"]


def served(session, namespace: str, worker_id: str) -> int:
    replies = [r for r in session.get(info_key(namespace, worker_id), timeout=5) if r.ok]
    return msgpack.unpackb(replies[0].ok.payload.to_bytes())["evaluations"]


@pytest.fixture
def kind_worker(router, namespace, session):
    """``kind_worker(id, kind)``: a real serving loop announcing ``kind``, with the simulator behind it."""
    started: list[subprocess.Popen] = []

    def start(worker_id: str, kind: str) -> subprocess.Popen:
        args = ["--connect", router, "--namespace", namespace, "--id", worker_id, "--kind", kind]
        started.append(subprocess.Popen([sys.executable, "-m", "tests.kind_worker", *args]))
        wait_for_workers(session, namespace, len(started))
        return started[-1]

    yield start
    stop_processes(started)


def evolve_on(tmp_path, router, namespace, kind: str, name: str, *extra: str):
    animat(
        "evolve", *MICH1, "--connect", router, "--namespace", namespace, "--evaluate-on", kind,
        "--wait-workers", "60", "--quiet", "--out", tmp_path / name, *extra,
    )  # fmt: skip
    return fitness_columns(tmp_path / name)


@pytest.mark.slow
def test_sim_run_never_reaches_a_robot_worker_and_a_robot_run_only_robots(
    tmp_path, router, namespace, session, kind_worker
):
    kind_worker("sim1", "sim")
    kind_worker("robot1", "robot")
    animat("evolve", *MICH1, "--in-process", "--quiet", "--out", tmp_path / "ref")
    reference = fitness_columns(tmp_path / "ref")
    assert evolve_on(tmp_path, router, namespace, "sim", "sim") == reference
    assert (served(session, namespace, "sim1"), served(session, namespace, "robot1")) == (4, 0)
    assert evolve_on(tmp_path, router, namespace, "robot", "robot") == reference
    assert (served(session, namespace, "sim1"), served(session, namespace, "robot1")) == (4, 4)
    assert evolve_on(tmp_path, router, namespace, "any", "any") == reference
    assert served(session, namespace, "sim1") + served(session, namespace, "robot1") == 12


@pytest.mark.slow
def test_robot_run_waits_for_a_robot_worker_and_says_so(tmp_path, router, namespace, kind_worker):
    kind_worker("sim1", "sim")
    proc = animat(
        "evolve", *MICH1, "--connect", router, "--namespace", namespace, "--evaluate-on", "robot",
        "--wait-workers", "3", "--out", tmp_path / "run", check=False, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "no robot workers alive" in proc.stderr and "no worker joined within 3 s" in proc.stderr


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--evaluate-on", "robot", "--in-process"], "--evaluate-on robot needs workers over zenoh"),
        (["--evaluate-on", "robot"], "--evaluate-on robot needs a zenoh network a robot worker can join"),
        (["--robot-timeout", "0"], "--robot-timeout must be positive"),
    ],
)
def test_bad_kind_flags_are_one_line_errors(tmp_path, flags, message):
    proc = animat("evolve", *flags, "--out", tmp_path / "run", check=False, timeout=60)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()
