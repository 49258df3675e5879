"""The shipped deployment configs (deploy/zenoh/*.json5): they parse, and a router, a worker and a
coordinator started from them (with only the port overridden) complete a run on loopback."""

import json
import uuid
from pathlib import Path

import pytest
import zenoh

from coordinator.evaluation.launch import free_loopback_port, stop_processes
from shared import zenoh_config
from tests.helpers import animat, spawn

ZENOH_DIR = Path(__file__).resolve().parents[1] / "deploy" / "zenoh"
ROUTER, WORKER, COORDINATOR = (ZENOH_DIR / f"{name}.json5" for name in ("router", "worker", "coordinator"))
SHIPPED = "tcp/127.0.0.1:7447"


def get(config: zenoh.Config, key: str):
    return json.loads(config.get_json(key))


@pytest.mark.parametrize(
    "path, mode",
    [(ROUTER, "router"), (WORKER, "client"), (COORDINATOR, "client")],
    ids=["router", "worker", "coordinator"],
)
def test_config_file_parses(path, mode):
    config = zenoh.Config.from_file(str(path))
    assert get(config, "mode") == mode
    assert get(config, "scouting/multicast/enabled") is False
    listen = get(config, "listen/endpoints")
    assert not any("0.0.0.0" in e or "[::]" in e for e in listen), listen
    if mode == "router":
        assert listen == [SHIPPED]
    else:
        assert listen == [] and get(config, "connect/endpoints") == [SHIPPED]
    if path == WORKER:
        assert get(config, "transport/link/tx/lease") == 2000


def test_flags_replace_the_files_endpoints():
    """--listen/--connect replace (not extend) the file's endpoints, so the tests never touch 7447."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    router = zenoh_config.build_config("router", listen=[endpoint], config_file=str(ROUTER))
    assert get(router, "listen/endpoints") == [endpoint]
    for path in (WORKER, COORDINATOR):
        client = zenoh_config.build_config(connect=[endpoint], config_file=str(path))
        assert get(client, "connect/endpoints") == [endpoint]
        assert get(client, "mode") == "client" and get(client, "listen/endpoints") == []
        assert get(client, "transport/link/tx/lease") == 2000


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_shipped_configs_run_end_to_end(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    namespace = f"d{uuid.uuid4().hex[:8]}"
    procs = []
    try:
        router = spawn("router", "--zenoh-config", ROUTER, "--listen", endpoint)
        procs.append(router)
        line = router.stdout.readline()
        assert f"listening on {endpoint}" in line, router.stderr.read()
        procs.append(
            spawn(
                "worker",
                "--zenoh-config",
                WORKER,
                "--connect",
                endpoint,
                "--namespace",
                namespace,
                "--id",
                "deploy-w1",
            )
        )
        animat(
            "evolve",
            "--algorithm",
            "pitt1",
            "--maze",
            "corridor",
            "--generations",
            "2",
            "--zenoh-config",
            COORDINATOR,
            "--connect",
            endpoint,
            "--namespace",
            namespace,
            "--wait-workers",
            "60",
            "--quiet",
            "--out",
            tmp_path / "run",
        )
        assert len((tmp_path / "run" / "generations.jsonl").read_text().splitlines()) == 2
        out = animat(
            "workers",
            "--zenoh-config",
            COORDINATOR,
            "--connect",
            endpoint,
            "--namespace",
            namespace,
            "--json",
        ).stdout
        listed = [json.loads(line) for line in out.splitlines()]
        assert [w["worker_id"] for w in listed] == ["deploy-w1"]
        assert listed[0]["evaluations"] > 0
        assert all(p.poll() is None for p in procs)
    finally:
        stop_processes(procs)
    assert [p.returncode for p in procs] == [0, 0]
