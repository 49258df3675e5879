"""Across hosts: a router, the coordinator and workers in separate network namespaces joined by veth pairs.

Needs root and iproute2 (``ip netns``); skips and says why otherwise. Only
addresses inside namespaces this test creates are used (10.201.x.0/24).
"""

import os
import shutil
import subprocess
import sys

import pytest

from coordinator.evaluation.launch import stop_processes
from tests.helpers import fitness_columns


def ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


def netns_available() -> str | None:
    if os.geteuid() != 0:
        return "needs root to create network namespaces"
    if shutil.which("ip") is None:
        return "needs iproute2's ip command"
    probe = f"animat-probe-{os.getpid()}"
    try:
        ip("netns", "add", probe)
    except subprocess.CalledProcessError as exc:
        return f"cannot create network namespaces here ({exc.stderr.strip()})"
    ip("netns", "del", probe)
    return None


why = netns_available()


@pytest.fixture
def hosts():
    """Three 'hosts' r (router), c (coordinator), w (workers); r is joined to c and to w by veth pairs."""
    tag = os.getpid() % 10000
    names = {role: f"animat-{role}-{tag}" for role in "rcw"}
    for ns in names.values():
        ip("netns", "add", ns)
    try:
        for role, subnet in (("c", 1), ("w", 2)):
            a, b = f"ar{role}{tag}", f"a{role}{tag}"
            ip("link", "add", a, "type", "veth", "peer", "name", b)
            ip("link", "set", a, "netns", names["r"])
            ip("link", "set", b, "netns", names[role])
            ip("-n", names["r"], "addr", "add", f"10.201.{subnet}.1/24", "dev", a)
            ip("-n", names[role], "addr", "add", f"10.201.{subnet}.2/24", "dev", b)
            ip("-n", names["r"], "link", "set", a, "up")
            ip("-n", names[role], "link", "set", b, "up")
        for ns in names.values():
            ip("-n", ns, "link", "set", "lo", "up")
        yield names
    finally:
        for ns in names.values():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def on(ns: str, *args: str) -> list[str]:
    return ["ip", "netns", "exec", ns, sys.executable, "-m", "coordinator.cli", *args]


@pytest.mark.slow  # multi-process (the quick loop has none)
@pytest.mark.skipif(why is not None, reason=why or "")
def test_run_across_hosts_through_a_router(tmp_path, hosts):
    args = ["--algorithm", "pitt1", "--maze", "corridor", "--seed", "21", "--generations", "3"]
    procs = []
    try:
        router = subprocess.Popen(
            on(hosts["r"], "router", "--listen", "tcp/10.201.1.1:7447", "--listen", "tcp/10.201.2.1:7447"),
            stdout=subprocess.PIPE,
            text=True,
        )
        procs.append(router)
        assert "listening" in router.stdout.readline()
        for i in range(2):
            procs.append(
                subprocess.Popen(
                    on(hosts["w"], "worker", "--connect", "tcp/10.201.2.1:7447", "--id", f"far{i}"),
                    stdout=subprocess.DEVNULL,
                )
            )
        run = subprocess.run(
            on(
                hosts["c"],
                "evolve",
                *args,
                "--connect",
                "tcp/10.201.1.1:7447",
                "--wait-workers",
                "60",
                "--quiet",
                "--out",
                str(tmp_path / "far"),
            ),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert run.returncode == 0, run.stderr
        local = subprocess.run(
            [
                sys.executable,
                "-m",
                "coordinator.cli",
                "evolve",
                *args,
                "--in-process",
                "--quiet",
                "--out",
                str(tmp_path / "local"),
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert local.returncode == 0, local.stderr
        assert fitness_columns(tmp_path / "far") == fitness_columns(tmp_path / "local")
    finally:
        stop_processes(procs)
