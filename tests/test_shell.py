"""What a user at the shell sees: watching a local run by its directory, waiting and joining, paths."""

import json
import os
import re
import signal
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from coordinator.evaluation.launch import free_loopback_port, stop_processes
from tests.helpers import animat, rest_of_output, spawn

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_monitor_and_workers_on_a_local_run_directory(tmp_path):
    run = tmp_path / "local"
    args = ["--maze", "warehouse", "--generations", "400", "--workers", "1", "--json", "--out", run]
    coordinator = spawn("evolve", *args)
    monitor = None
    try:
        for _ in range(2):
            assert coordinator.stdout.readline(), coordinator.stderr.read()
        listed = animat("workers", run).stdout.splitlines()
        assert listed[-1] == "1 workers alive" and listed[1].startswith("local-")
        assert stat.S_IMODE((run / "endpoint.json").stat().st_mode) == 0o600
        (endpoint,) = json.loads((run / "endpoint.json").read_text())["connect"]
        assert endpoint.startswith("unixsock-stream/")
        assert (
            f"pid={coordinator.pid},"
            not in subprocess.run(["ss", "-ltnupH"], capture_output=True, text=True, check=True).stdout
        )  # the embedded default listens on no TCP or UDP port
        if os.geteuid() == 0:
            a_stranger_cannot_join(run, endpoint)
        monitor = spawn("monitor", run)  # its network, namespace and run id come from the directory
        while " gen    3 " not in (line := monitor.stdout.readline()):
            assert line, monitor.stderr.read()
        coordinator.send_signal(signal.SIGINT)
        assert coordinator.wait(timeout=60) == 130
        out, err = rest_of_output(monitor, timeout=60)
        assert monitor.returncode == 0, err
    finally:
        stop_processes([p for p in (coordinator, monitor) if p is not None])
    assert out.splitlines()[-1] == "local  stopped"
    assert not (run / "endpoint.json").exists()
    for command in ("monitor", "workers"):
        proc = animat(command, run, check=False)
        assert proc.returncode == 2 and re.fullmatch(
            rf"animat: error: {re.escape(str(run))}: no animat evolve is running it now "
            rf"\(\d+ generations recorded; see them with: animat plot {re.escape(str(run))}\)\n",
            proc.stderr,
        ), proc.stderr


STRANGER = """
import sys, zenoh
try:
    open(sys.argv[1] + "/endpoint.json").read()
    print("read endpoint.json")
except PermissionError:
    pass
config = zenoh.Config()
config.insert_json5("mode", '"client"')
config.insert_json5("connect/endpoints", '["' + sys.argv[2] + '"]')
try:
    zenoh.open(config).close()
    print("joined")
except zenoh.ZError:
    pass
"""


def a_stranger_cannot_join(run: Path, endpoint: str) -> None:
    """Another user of the host (nobody), who knows the endpoint (``ps`` shows the local workers'
    ``--connect``), can neither read the run's endpoint.json nor open a session on the run's network."""
    proc = subprocess.run(
        ["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups", sys.executable, "-c", STRANGER]
        + [str(run), endpoint],
        capture_output=True,
        text=True,
        timeout=60,
        cwd="/",
    )
    assert proc.returncode == 0 and proc.stdout == "", proc.stdout + proc.stderr


@pytest.mark.slow
def test_worker_says_when_it_waits_joins_and_leaves(namespace):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    worker = spawn("worker", "--connect", endpoint, "--id", "talker", "--namespace", namespace)
    router = None
    try:
        line = worker.stderr.readline()  # after 2 s, then after 10 s, 20 s, 40 s, ... more
        assert re.fullmatch(
            rf"animat: worker talker: waiting for a zenoh router at {endpoint} \(\d s so far\)\n", line
        )
        router = spawn("router", "--listen", endpoint)
        assert "listening" in router.stdout.readline()
        line = worker.stderr.readline()
        assert line == f"animat: worker talker joined {endpoint} (namespace {namespace})\n"
        worker.send_signal(signal.SIGTERM)
        _, err = rest_of_output(worker, timeout=30)
    finally:
        stop_processes([p for p in (worker, router) if p is not None])
    assert worker.returncode == 0
    assert re.fullmatch(r"animat: worker talker left after \d+ s \(0 evaluations served, 0 errors\)\n", err)


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_a_coordinator_with_no_workers_says_how_long_and_how_to_bound_it(tmp_path, router, namespace):
    coordinator = spawn("evolve", "--connect", router, "--namespace", namespace, "--out", tmp_path / "r")
    try:
        assert "run directory" in coordinator.stderr.readline()
        assert coordinator.stderr.readline() == (
            f"no sim worker in namespace '{namespace}' yet: waiting for one to join "
            "(2 s so far; --wait-workers S stops waiting after S s)\n"
        )
        coordinator.send_signal(signal.SIGINT)
        assert coordinator.wait(timeout=30) == 130
    finally:
        stop_processes([coordinator])


def test_run_directory_names_carry_the_start(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "coordinator.cli", "evolve", "--maze", "warehouse", "--start", "closed"]
        + ["--generations", "1", "--seed", "3", "--in-process", "--quiet"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stderr
    (made,) = (tmp_path / "runs").iterdir()
    assert re.fullmatch(r"pitt1-warehouse-closed-seed3-\d{8}-\d{6}", made.name)
    assert f"(runs/{made.name}/best.json)" in proc.stdout


def test_every_path_the_readme_names_exists():
    """Files and directories of the repository that README.md names, and the run directories its
    commands make (--out) before other commands use them."""
    readme = (ROOT / "README.md").read_text()
    named = set(
        re.findall(
            r"(?<![\w/.])((?:docs|benchmarks|deploy|shared|coordinator|worker|tests)/[\w./-]*\w)", readme
        )
    )
    assert named, "no paths found"
    missing = [p for p in sorted(named) if not (ROOT / p).exists()]
    assert not missing, missing
    made = set(re.findall(r"--out (runs/[\w.-]+)", readme))
    used = set(re.findall(r"animat (?:show|plot|rules|export|monitor|workers) ((?:runs/[\w.-]+ ?)+)", readme))
    used = {run for group in used for run in group.split() if "RUN" not in run and "..." not in run}
    assert used <= made, used - made


def test_monitor_table_names_a_run_known_by_its_records_alone():
    import io

    from rich.console import Console

    from coordinator.results.monitor import _table

    record = {"run": "r1", "generation": 0, "best": 1.0, "mean": 0.5, "worst": 0.0, "evaluations": 40,
              "collided": 3, "adequate": False, "wall_time": 0.02}  # fmt: skip
    console = Console(width=200, file=io.StringIO(), record=True)
    console.print(_table([record], [], {}))  # from the history, before any status arrived
    text = console.export_text()
    assert "no run seen yet" not in text and "r1: running" in text
    console.print(_table([], [], {}))
    assert "no run seen yet" in console.export_text()
