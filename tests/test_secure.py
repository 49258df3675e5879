"""The secure deployment (deploy/make-certs, animat router --secure, --tls): real processes on loopback."""

import shutil
import subprocess
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from coordinator.evaluation.launch import free_loopback_port, stop_processes
from shared import secure, zenoh_config
from shared.protocol import PROTOCOL_VERSION, alive_pattern, eval_key, info_key
from tests.helpers import animat, fitness_columns, spawn

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="deploy/make-certs needs openssl"),
]

MAKE_CERTS = Path(__file__).resolve().parents[1] / "deploy" / "make-certs"
RUN = ["--algorithm", "pitt1", "--maze", "warehouse", "--start", "open", "--seed", "11", "--generations", "3"]


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    directory = tmp_path_factory.mktemp("certs")
    for role, *names in (
        ("router", "127.0.0.1"),
        ("worker", "w1", "w2", "w3"),
        ("coordinator", "c1"),
        ("monitor", "m1"),
    ):
        subprocess.run([MAKE_CERTS, directory, role, *names], check=True, capture_output=True)
    return directory


@pytest.fixture(scope="module")
def namespace():
    return f"s{uuid.uuid4().hex[:8]}"


@pytest.fixture(scope="module")
def secure_router(certs, namespace):
    """``animat router --secure`` on a free loopback TLS port; yields its endpoint."""
    endpoint = f"tls/127.0.0.1:{free_loopback_port()}"
    proc = spawn("router", "--secure", certs, "--namespace", namespace, "--listen", endpoint)
    line = proc.stdout.readline()
    assert "mutual TLS, access control" in line and "3 workers" in line, proc.stderr.read()
    yield endpoint
    stop_processes([proc])


def open_as(endpoint: str, bundle: Path | None) -> zenoh.Session:
    config = zenoh_config.build_config(connect=[endpoint])
    if bundle is not None:
        secure.insert_client_tls(config, bundle)
    return zenoh_config.open_session(config, wait=5, what="test")


def tokens(session, namespace) -> list[str]:
    return sorted(
        str(r.ok.key_expr) for r in session.liveliness().get(alive_pattern(namespace), timeout=2) if r.ok
    )


def replies(session, key) -> list:
    return list(
        session.get(key, timeout=3, target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE)
    )


def test_a_client_without_a_certificate_of_the_ca_cannot_connect(secure_router, certs, tmp_path):
    with pytest.raises(ValueError, match=secure_router):
        open_as(secure_router, None)
    subprocess.run([MAKE_CERTS, tmp_path / "other", "worker", "w1"], check=True, capture_output=True)
    with pytest.raises(ValueError, match=secure_router):
        open_as(secure_router, tmp_path / "other" / "workers" / "w1")  # the right name, another CA
    proc = animat("workers", "--connect", secure_router, check=False)
    assert proc.returncode == 2 and "give --tls BUNDLE" in proc.stderr


def test_a_worker_certificate_holds_only_its_own_id_and_a_monitor_only_reads(secure_router, certs, namespace):
    worker = spawn(
        "worker",
        "--connect",
        secure_router,
        "--tls",
        certs / "workers" / "w1",
        "--namespace",
        namespace,
        "--id",
        "w1",
    )
    try:
        with open_as(secure_router, certs / "coordinators" / "c1") as coordinator:
            deadline = time.monotonic() + 60
            while not tokens(coordinator, namespace) and time.monotonic() < deadline:
                time.sleep(0.2)
            (real,) = tokens(coordinator, namespace)
            with open_as(secure_router, certs / "workers" / "w2") as impostor:
                asked = []
                queryable = impostor.declare_queryable(eval_key(namespace, "w1"), lambda q: asked.append(q))
                fake = (
                    f"{namespace}/alive/worker/w1/sim/16/{PROTOCOL_VERSION}/elsewhere/{impostor.info.zid()}"
                )
                token = impostor.liveliness().declare_token(fake)
                time.sleep(1)
                assert tokens(coordinator, namespace) == [real]  # w2's announcement as w1 never arrives
                (reply,) = replies(coordinator, eval_key(namespace, "w1"))  # only the real w1 answers
                assert reply.err is not None and not asked  # (an empty payload is a bad request)
                token.undeclare()
                queryable.undeclare()
            with open_as(secure_router, certs / "monitors" / "m1") as monitor:
                assert tokens(monitor, namespace) == [real]
                assert replies(monitor, eval_key(namespace, "w1")) == []
                (info,) = replies(monitor, info_key(namespace, "w1"))
                assert info.ok is not None
        assert worker.poll() is None
    finally:
        stop_processes([worker])


def test_a_run_across_a_secure_router_equals_in_process(secure_router, certs, namespace, tmp_path):
    workers = [
        spawn(
            "worker",
            "--connect",
            secure_router,
            "--tls",
            certs / "workers" / w,
            "--namespace",
            namespace,
            "--id",
            w,
        )
        for w in ("w2", "w3")
    ]
    try:
        animat(
            "evolve",
            *RUN,
            "--connect",
            secure_router,
            "--tls",
            certs / "coordinators" / "c1",
            "--namespace",
            namespace,
            "--wait-workers",
            "60",
            "--quiet",
            "--out",
            tmp_path / "secure",
        )
        animat("evolve", *RUN, "--in-process", "--quiet", "--out", tmp_path / "local")
        assert fitness_columns(tmp_path / "secure") == fitness_columns(tmp_path / "local")
    finally:
        stop_processes(workers)
