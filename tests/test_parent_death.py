"""Local workers die with their coordinator, however it ends and at any moment, warm-up included."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from coordinator.evaluation.launch import _die_with_parent, free_loopback_port
from tests.helpers import PITT1, spawn

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's"
)

# A coordinator reduced to its launcher: local workers on a port nobody listens on (they warm up,
# then keep trying to connect), then nothing until it is killed.
COORDINATOR = """
import sys, time
from coordinator.evaluation.launch import start_local_workers
start_local_workers(2, sys.argv[1], sys.argv[2])
print("started", flush=True)
time.sleep(600)
"""


def local_workers_of(coordinator: int) -> list[int]:
    """The live (not zombie) processes of the local workers ``coordinator`` started."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().split(b"\0")
            state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue  # gone meanwhile
        if f"local-{coordinator}-".encode() in b" ".join(cmdline) and state not in ("Z", "X"):
            found.append(int(proc.name))
    return found


def kill_and_outlive(coordinator: subprocess.Popen, n: int) -> float:
    """SIGKILL ``coordinator`` (its ``n`` local workers up); how long its last worker outlived it (s)."""
    workers = local_workers_of(coordinator.pid)
    assert len(workers) == n, workers
    coordinator.kill()
    coordinator.wait()
    killed = time.monotonic()
    try:
        while local_workers_of(coordinator.pid) and time.monotonic() - killed < 5:
            time.sleep(0.02)
        return time.monotonic() - killed
    finally:
        for pid in local_workers_of(coordinator.pid):  # a failing run leaves no orphans behind
            os.kill(pid, signal.SIGKILL)


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.0, 0.05, 0.2, 0.5, 1.0])
def test_local_workers_die_with_a_coordinator_killed_while_they_warm_up(delay):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    coordinator = subprocess.Popen(
        [sys.executable, "-c", COORDINATOR, endpoint, f"t{os.getpid()}"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert coordinator.stdout.readline().strip() == "started"
        time.sleep(delay)  # the workers are still starting their interpreter, importing, or compiling
        outlived = kill_and_outlive(coordinator, 2)
    finally:
        if coordinator.poll() is None:
            coordinator.kill()
    assert outlived < 2.0, f"a worker outlived its coordinator by {outlived:.1f} s"


@pytest.mark.slow
def test_local_workers_die_with_animat_evolve_killed_while_they_warm_up(tmp_path):
    coordinator = spawn(
        "evolve", *PITT1, "--workers", "2", "--namespace", f"t{os.getpid()}", "--out", tmp_path / "run"
    )
    try:
        said = ""
        while "started 2 local worker processes" not in said:  # rich wraps lines at 80 columns
            line = coordinator.stderr.readline()
            assert line, said
            said += " " + line.rstrip("\n")
        outlived = kill_and_outlive(coordinator, 2)
    finally:
        if coordinator.poll() is None:
            coordinator.kill()
    assert outlived < 2.0, f"a worker outlived its coordinator by {outlived:.1f} s"


# A coordinator that dies between forking a worker and the worker's setting its parent-death
# signal (the race the check after prctl closes): the worker must not go on.
RACE = """
import os, time
from coordinator.evaluation.launch import _die_with_parent
r, w = os.pipe()
if os.fork() == 0:  # the coordinator
    preexec, coordinator = _die_with_parent(), os.getpid()
    if os.fork() == 0:  # its worker, between fork and exec
        while os.getppid() == coordinator:
            time.sleep(0.01)
        os.write(w, b"orphaned;")
        preexec()
        os.write(w, b"went on;")
    os._exit(0)
os.close(w)
os.wait()
out = b""
while chunk := os.read(r, 100):
    out += chunk
print(out.decode())
"""


def test_a_worker_whose_coordinator_died_before_its_signal_was_set_exits():
    out = subprocess.run([sys.executable, "-c", RACE], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "orphaned;", out


def test_no_parent_death_signal_from_another_thread_than_the_main_one():
    """The signal follows the thread that forks: a pool started from a thread that ends would
    lose its workers with it."""
    assert _die_with_parent() is not None
    got = []
    thread = threading.Thread(target=lambda: got.append(_die_with_parent()))
    thread.start()
    thread.join()
    assert got == [None]
