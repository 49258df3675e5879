"""Real processes and real zenoh sessions on loopback: a router, workers, and a client session."""

from __future__ import annotations

import itertools
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
import uuid

import pytest
import zenoh

from coordinator.evaluation.launch import free_loopback_port, stop_processes
from shared import zenoh_config
from shared.protocol import alive_pattern
from tests.helpers import spawn

_ids = itertools.count()

# ROS 2 (tests/test_ros_graph.py and every process it starts): DDS discovery stays on this host, in a
# domain of this run's own so two runs side by side never meet, and rclpy's logs stay out of ~/.ros.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="animat-ros-log-"))


@pytest.fixture(scope="module")
def router():
    """A zenoh router (``animat router``) on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    proc = spawn("router", "--listen", endpoint)
    line = proc.stdout.readline()
    assert "listening" in line, proc.stderr.read()
    yield endpoint
    stop_processes([proc])


@pytest.fixture
def namespace():
    """A namespace of its own per test, so workers of one test never serve another."""
    return f"t{uuid.uuid4().hex[:8]}"


@pytest.fixture
def session(router):
    with zenoh.open(zenoh_config.build_config(connect=[router])) as s:
        yield s


def wait_for_workers(session: zenoh.Session, namespace: str, n: int, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if len([r for r in session.liveliness().get(alive_pattern(namespace), timeout=1) if r.ok]) >= n:
            return
        time.sleep(0.1)
    raise AssertionError(f"{n} workers did not come up in {timeout} s")


@pytest.fixture
def robot():
    """A robot name of its own per test (topics live under it)."""
    return f"r{uuid.uuid4().hex[:6]}"


@pytest.fixture
def procs():
    """Processes a test starts (e.g. the robot chain); stopped after it, a SIGSTOPped one resumed first."""
    started: list[subprocess.Popen] = []
    yield started
    for p in started:
        if p.poll() is None:
            p.send_signal(signal.SIGCONT)
    stop_processes(started)


@pytest.fixture
def workers(router, namespace, session):
    """Start workers: ``workers(n)`` -> list of Popen; all are stopped after the test."""
    started: list[subprocess.Popen] = []

    def start(n: int, *extra: str, wait: bool = True) -> list[subprocess.Popen]:
        procs = [
            spawn("worker", "--connect", router, "--namespace", namespace, "--id", f"w{next(_ids)}", *extra)
            for _ in range(n)
        ]
        started.extend(procs)
        if wait:
            wait_for_workers(session, namespace, len([p for p in started if p.poll() is None]))
        return procs

    yield start
    stop_processes(started)


@pytest.fixture
def rogues(router, namespace):
    """Start misbehaving workers (tests/rogue_worker.py): ``rogues(id, behaviour, *extra)``."""
    started: list[subprocess.Popen] = []

    def start(worker_id: str | None, behaviour: str, *extra: str) -> subprocess.Popen:
        """A rogue worker ``worker_id``; None: a wildcard queryable announcing nothing, whose
        session id is then the process's ``zid``."""
        command = ["-m", "tests.rogue_worker", "--connect", router, "--namespace", namespace]
        command += ["--wildcard"] if worker_id is None else ["--id", worker_id]
        started.append(
            subprocess.Popen(
                [sys.executable, *command, "--behaviour", behaviour, *extra],
                stdout=subprocess.DEVNULL if worker_id else subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
            )
        )
        if worker_id is None:
            started[-1].zid = started[-1].stdout.readline().strip()
            assert started[-1].zid, "the wildcard rogue did not start"
        return started[-1]

    yield start
    stop_processes(started)
