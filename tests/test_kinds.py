"""Routing by worker kind (--evaluate-on), with real processes and real zenoh on loopback."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import msgpack
import pytest

from coordinator.evaluation.launch import stop_processes
from coordinator.evaluation.routing import worker_activity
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


def evolve_on(tmp_path, router, namespace, kind: str, name: str, *extra: str) -> subprocess.CompletedProcess:
    """``animat evolve`` of MICH1 (then ``extra``) on workers of ``kind`` into ``tmp_path / name``."""
    return animat(
        "evolve", *MICH1, "--connect", router, "--namespace", namespace, "--evaluate-on", kind,
        "--wait-workers", "60", "--out", tmp_path / name, *extra,
    )  # fmt: skip


def reference(tmp_path) -> list[tuple]:
    animat("evolve", *MICH1, "--in-process", "--quiet", "--out", tmp_path / "ref")
    return fitness_columns(tmp_path / "ref")


@pytest.mark.slow
def test_sim_run_never_reaches_a_robot_worker_and_a_robot_run_only_robots(
    tmp_path, router, namespace, session, kind_worker
):
    kind_worker("sim1", "sim")
    kind_worker("robot1", "robot")
    expected = reference(tmp_path)
    for kind, served_after in (("sim", (4, 0)), ("robot", (4, 4))):
        evolve_on(tmp_path, router, namespace, kind, kind)
        assert fitness_columns(tmp_path / kind) == expected
        assert (served(session, namespace, "sim1"), served(session, namespace, "robot1")) == served_after
    evolve_on(tmp_path, router, namespace, "any", "any")
    assert fitness_columns(tmp_path / "any") == expected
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
        (["--validate-on", "robot", "--evaluate-on", "any"], "run.validate_on compares simulated"),
        (["--validate-on", "robot"], "--validate-on robot needs a zenoh network a robot worker can join"),
        (["--robot-timeout", "0"], "--robot-timeout must be positive"),
        (["--validate-every", "0"], "--validate-every must be positive"),
    ],
)
def test_bad_kind_flags_are_one_line_errors(tmp_path, flags, message):
    proc = animat("evolve", *flags, "--out", tmp_path / "run", check=False, timeout=60)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()


def validations(run_dir) -> list[dict]:
    """validation.jsonl's records; a NaN or Infinity (not standard JSON) fails the test."""
    lines = (run_dir / "validation.jsonl").read_text().splitlines()
    strict = {"parse_constant": lambda c: pytest.fail(f"not standard JSON: {c}")}
    return [json.loads(line, **strict) for line in lines]


def figure_width(tmp_path, run_dir) -> int:
    animat("plot", run_dir, "-o", tmp_path / "fig.png")
    from matplotlib.image import imread

    return imread(tmp_path / "fig.png").shape[1]


@pytest.mark.slow
def test_validation_on_a_robot_is_recorded_resumed_and_plotted_and_changes_no_result(
    tmp_path, router, namespace, kind_worker
):
    kind_worker("sim1", "sim")
    kind_worker("robot1", "robot")
    validate = ["--validate-on", "robot", "--validate-every", "2"]
    evolve_on(tmp_path, router, namespace, "sim", "run", *validate, "--generations", "2")
    assert [v["generation"] for v in validations(tmp_path / "run")] == [0, 1]  # 0 is due, 1 the last
    animat(
        "evolve", "--resume", tmp_path / "run", "--generations", "4", "--connect", router,
        "--namespace", namespace, "--quiet",
    )  # fmt: skip
    assert fitness_columns(tmp_path / "run") == reference(tmp_path)
    records = validations(tmp_path / "run")
    assert [v["generation"] for v in records] == [0, 1, 2, 3]  # kept, not redone, and resumed
    best = {r["generation"]: r for r in map(json.loads, (tmp_path / "run/generations.jsonl").open())}
    assert records[0]["sim_distance"] == best[0]["best_distance"]
    for v in records:
        assert v["worker"] == "robot1" and v["wall_time"] > 0 and v["best_generation"] <= v["generation"]
        assert (v["robot_distance"], v["robot_collided"], v["robot_steps"]) == (
            v["sim_distance"], v["sim_collided"], v["sim_steps"],
        )  # fmt: skip
    assert figure_width(tmp_path, tmp_path / "run") == 1500  # a third panel: the reality gap
    assert figure_width(tmp_path, tmp_path / "ref") == 1000


@pytest.mark.slow
def test_without_a_robot_worker_validation_gives_up_after_validate_wait(
    tmp_path, router, namespace, kind_worker
):
    kind_worker("sim1", "sim")
    started = time.monotonic()
    validate = ["--validate-on", "robot", "--validate-wait", "2"]
    proc = evolve_on(tmp_path, router, namespace, "sim", "run", *validate)
    assert time.monotonic() - started < 30
    assert "validation: gave up on generations 0 and 3 after 2 s" in proc.stderr, proc.stderr
    assert fitness_columns(tmp_path / "run") == reference(tmp_path)
    assert not (tmp_path / "run/validation.jsonl").exists()


def test_worker_activity_shows_a_robots_name_state_and_trial_progress():
    robot = {"kind": "robot", "robot": "r1", "state": "running", "trial_step": 500, "trial_max_steps": 2000}
    assert worker_activity(robot) == "r1: running 500/2000 (25 %)"
    assert worker_activity({**robot, "state": "resetting"}) == "r1: resetting"
    assert worker_activity({"kind": "robot"}) == "?: ?"
    assert worker_activity({"kind": "sim", "busy": True}) == "busy"
    assert worker_activity({"kind": "sim", "busy": False}) == "idle"
