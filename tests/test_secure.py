"""The secure deployment (deploy/make-certs, animat router --secure, --tls): real processes on loopback."""

import json
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from coordinator.evaluation.launch import free_loopback_port, stop_processes
from shared import secure, zenoh_config
from shared.protocol import PROTOCOL_VERSION, alive_pattern, eval_key, info_key, run_key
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
        ("worker", "--robot", "r1", "rw1"),
        ("robot", "r1"),
        ("coordinator", "c1", "c2"),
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
    assert "mutual TLS, access control" in line and "4 workers" in line, proc.stderr.read()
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


def received(session, key: str) -> list[bytes]:
    """Collects the payloads ``session`` is sent on ``key``."""
    got: list[bytes] = []
    session.declare_subscriber(key, lambda sample: got.append(sample.payload.to_bytes()))
    return got


def test_a_coordinator_certificate_speaks_only_for_its_own_runs(secure_router, certs, namespace):
    with (
        open_as(secure_router, certs / "coordinators" / "c1") as c1,
        open_as(secure_router, certs / "coordinators" / "c2") as c2,
        open_as(secure_router, certs / "monitors" / "m1") as monitor,
        open_as(secure_router, certs / "workers" / "w3") as worker,
    ):
        records = received(monitor, run_key(namespace, "*"))
        alive = [c1.liveliness().declare_token(run_key(namespace, "c1:run", "alive"))]
        alive.append(c2.liveliness().declare_token(run_key(namespace, "c1:other", "alive")))
        mine, theirs = run_key(namespace, "c1:run", "history"), run_key(namespace, "c2:run", "history")
        c1.declare_queryable(mine, lambda q: q.reply(mine, b"c1"))
        c2.declare_queryable(theirs, lambda q: (q.reply(mine, b"c2 as c1"), q.reply(theirs, b"c2")))
        c2.declare_queryable(run_key(namespace, "*", "history"), lambda q: q.reply(mine, b"c2 as anyone"))
        time.sleep(1)
        for session, run_id in ((c2, "c1:run"), (c2, "run"), (c1, "c1:run"), (c2, "c2:run")):
            session.put(run_key(namespace, run_id), json.dumps({"run": run_id, "generation": 12345}))
        history = replies(monitor, run_key(namespace, "*", "history"))
        time.sleep(0.5)
        assert sorted(r.ok.payload.to_bytes() for r in history) == [b"c1", b"c2"]
        assert sorted(json.loads(r)["run"] for r in records) == ["c1:run", "c2:run"]
        live = worker.liveliness().get(run_key(namespace, "*", "alive"), timeout=2)  # as worker.serve asks
        assert [str(r.ok.key_expr) for r in live if r.ok] == [run_key(namespace, "c1:run", "alive")]
        for token in alive:
            token.undeclare()


def test_a_worker_certificate_cannot_claim_robot_kind_nor_drive_or_stop_a_robot(
    secure_router, certs, namespace
):
    def token(worker_id: str, kind: str, session) -> str:
        return f"{namespace}/alive/worker/{worker_id}/{kind}/1/{PROTOCOL_VERSION}/h/{session.info.zid()}"

    with (
        open_as(secure_router, certs / "coordinators" / "c1") as coordinator,
        open_as(secure_router, certs / "workers" / "w1") as sim,
        open_as(secure_router, certs / "workers" / "rw1") as robot_worker,
        open_as(secure_router, certs / "robots" / "r1") as robot,
        open_as(secure_router, certs / "monitors" / "m1") as operator,
    ):
        commands, odometry = received(robot, "r1/cmd_vel"), received(robot_worker, "r1/odom")
        stops = received(robot_worker, f"{namespace}/robot/r1/stop")
        declared = [
            sim.liveliness().declare_token(token("w1", "robot", sim)),
            sim.liveliness().declare_token(token("w1", "sim", sim)),
            robot_worker.liveliness().declare_token(token("rw1", "robot", robot_worker)),
            robot_worker.liveliness().declare_token(token("rw1", "sim", robot_worker)),
        ]
        time.sleep(1)
        sim.put("r1/cmd_vel", b"sim worker")
        sim.put("r1/odom", b"sim worker")
        coordinator.put("r1/cmd_vel", b"coordinator")
        robot_worker.put("r1/cmd_vel", b"robot worker")
        robot.put("r1/odom", b"robot")
        for session, who in ((operator, b"monitor"), (coordinator, b"coordinator"), (sim, b"sim worker")):
            session.put(f"{namespace}/robot/r1/stop", who)
        time.sleep(0.5)
        kinds = [key.split("/")[-6:-4] for key in tokens(coordinator, namespace)]
        assert kinds == [["rw1", "robot"], ["w1", "sim"]]  # each only of its certificate's kind
        assert commands == [b"robot worker"] and odometry == [b"robot"]
        assert sorted(stops) == [b"coordinator", b"monitor"]  # an operator's, never a worker's
        for t in declared:
            t.undeclare()


@pytest.mark.parametrize("ros", ["bridge", "rmw"])
def test_the_robot_chain_runs_in_secure_mode(secure_router, certs, namespace, tmp_path, ros):
    """robot-sim with the robot's certificate, robot-worker with a robot worker's, evolve with a
    coordinator's: the run evaluates every trial on the robot."""
    tls = ("--connect", secure_router, "--tls")
    procs = [
        spawn(
            "robot-sim",
            "--robot",
            "r1",
            "--maze",
            "corridor",
            "--lockstep",
            "--ros",
            ros,
            *tls,
            certs / "robots" / "r1",
        ),
        spawn(
            "robot-worker",
            "--robot",
            "r1",
            "--ros",
            ros,
            "--reset",
            "service:reset_positions",
            "--laser-yaw",
            "0",
            "--namespace",
            namespace,
            "--id",
            "rw1",
            *tls,
            certs / "workers" / "rw1",
        ),
    ]
    try:
        assert "robot-sim r1" in procs[0].stdout.readline(), procs[0].stderr.read()
        animat(
            "evolve",
            "--algorithm",
            "mich1",
            "--maze",
            "corridor",
            "--generations",
            "2",
            "--quiet",
            "--evaluate-on",
            "robot",
            "--wait-workers",
            "60",
            "--namespace",
            namespace,
            *tls,
            certs / "coordinators" / "c1",
            "--out",
            tmp_path / "robot",
        )
    finally:
        stop_processes(procs)
    said = procs[1].stdout.read()
    assert len(fitness_columns(tmp_path / "robot")) == 2
    assert said.count("robot r1: D=") >= 2, said + procs[1].stderr.read()


def test_a_certificate_that_the_router_would_refuse_is_a_one_line_error(certs, tmp_path):
    proc = animat(
        "robot-worker",
        "--robot",
        "r1",
        "--connect",
        "tls/127.0.0.1:1",
        "--tls",
        certs / "workers" / "w1",
        check=False,
    )
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1
    assert (
        "a sim worker's certificate; robot r1 needs one of deploy/make-certs DIR worker --robot r1"
        in proc.stderr
    )
    for bundle, worker_id, robot, message in (
        ("workers/w1", "w2", None, "is worker w1's certificate: it serves only as w1"),
        ("workers/rw1", None, None, "use it with animat robot-worker --robot r1"),
        ("workers/rw1", None, "r2", "robot r1's worker certificate; robot r2 needs one"),
        ("coordinators/c1", None, None, "a coordinator's certificate, not a worker's"),
    ):
        config = zenoh_config.build_config(connect=["tls/127.0.0.1:1"])
        secure.insert_client_tls(config, certs / bundle)
        with pytest.raises(ValueError, match=message):
            secure.worker_identity(config, worker_id, robot)
    config = zenoh_config.build_config(connect=["tls/127.0.0.1:1"])
    secure.insert_client_tls(config, certs / "workers" / "rw1")
    assert secure.worker_identity(config, None, "r1") == "rw1"  # --id defaults to the common name
    shutil.copytree(certs, tmp_path / "certs")
    subprocess.run([MAKE_CERTS, tmp_path / "certs", "monitor", "w1"], check=True, capture_output=True)
    with pytest.raises(ValueError, match="certificates of workers and monitors share the common name 'w1'"):
        secure.insert_router_security(zenoh.Config(), tmp_path / "certs", "animat")
    subprocess.run([MAKE_CERTS, tmp_path / "robot", "robot", "run"], check=True, capture_output=True)
    subprocess.run([MAKE_CERTS, tmp_path / "robot", "router", "127.0.0.1"], check=True, capture_output=True)
    with pytest.raises(ValueError, match="robot 'run': its topics' keys would overlap animat's"):
        secure.insert_router_security(zenoh.Config(), tmp_path / "robot", "animat")
