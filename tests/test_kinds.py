"""Worker kinds: routing (--evaluate-on), validation on a robot (--validate-on), robots in workers/monitor.

Real processes over a real router: ``animat worker`` for the simulator, and
``animat robot-sim --lockstep`` + ``animat robot-worker`` for the robot (the
whole ROS chain; a lockstep trial through it is the simulator's trial, up to
the ranges travelling as float32).
"""

from __future__ import annotations

import itertools
import json
import queue
import re
import threading
import time

import msgpack
import numpy as np
import pytest

from coordinator.cli import main
from coordinator.evaluation.launch import stop_processes
from coordinator.evaluation.routing import worker_activity
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.protocol import Request, encode_request, eval_key, info_key
from shared.sim import Robot
from tests.conftest import wait_for_workers
from tests.helpers import animat, fitness_columns, spawn
from tests.test_robot_chain import start_chain

SHORT = "[trial]\nmax_steps = 100\n"  # 10 s trials: a lockstep trial through the chain takes about 1 s
MICH1 = ("--algorithm", "mich1", "--maze", "corridor", "--seed", "3", "--generations", "3")


def info(session, namespace: str, worker_id: str) -> dict:
    replies = [r for r in session.get(info_key(namespace, worker_id), timeout=5) if r.ok]
    return msgpack.unpackb(replies[0].ok.payload.to_bytes())


def pool(session, namespace, router, workers, procs, robot) -> str:
    """A simulated worker and a robot (robot-sim --lockstep behind robot-worker ``robot``); the sim's id."""
    (sim,) = workers(1)
    start_chain(procs, router, namespace, robot)
    wait_for_workers(session, namespace, 2)
    return sim.args[sim.args.index("--id") + 1]


def evolve_on(tmp_path, router, namespace, kind: str, name: str, *extra: str, check: bool = True):
    """``animat evolve`` of MICH1 with 100-step trials on the workers of ``kind`` into ``tmp_path / name``."""
    (tmp_path / "short.toml").write_text(SHORT)
    args = [*MICH1, "--config", tmp_path / "short.toml", "--connect", router, "--namespace", namespace]
    return animat(
        "evolve", *args, "--evaluate-on", kind, "--wait-workers", "60", "--out", tmp_path / name, *extra,
        check=check,
    )  # fmt: skip


def reference(tmp_path, *extra: str) -> list[tuple]:
    """The in-process run of MICH1 (then ``extra``) with 100-step trials."""
    (tmp_path / "short.toml").write_text(SHORT)
    animat(
        "evolve",
        *MICH1,
        "--config",
        tmp_path / "short.toml",
        "--in-process",
        "--out",
        tmp_path / "ref",
        *extra,
    )
    return fitness_columns(tmp_path / "ref")


@pytest.mark.slow
def test_a_sim_run_never_reaches_a_robot_and_a_robot_run_only_robots(
    tmp_path, router, namespace, session, workers, procs, robot
):
    sim = pool(session, namespace, router, workers, procs, robot)

    def served() -> tuple[int, int]:
        return info(session, namespace, sim)["evaluations"], info(session, namespace, robot)["evaluations"]

    counts = [served()]
    evolve_on(tmp_path, router, namespace, "sim", "sim")
    counts.append(served())
    evolve_on(tmp_path, router, namespace, "robot", "robot", "--generations", "2")
    resumed = animat("evolve", "--resume", tmp_path / "robot", "--generations", "3")  # its network, recorded
    assert f"resuming on the network {tmp_path / 'robot'} recorded: --connect {router}" in resumed.stderr
    counts.append(served())
    assert counts == [(0, 0), (3, 0), (3, 3)]  # Mich1: one trial a generation


@pytest.mark.slow
def test_a_robot_run_waits_for_a_robot_worker_and_says_so(tmp_path, router, namespace, workers):
    workers(1)
    proc = evolve_on(tmp_path, router, namespace, "robot", "run", "--wait-workers", "3", check=False)
    assert proc.returncode == 2
    assert "no robot worker in namespace" in proc.stderr and "no worker joined within 3 s" in proc.stderr


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--evaluate-on", "robot", "--in-process"], "--evaluate-on robot needs workers over zenoh"),
        (["--evaluate-on", "robot"], "--evaluate-on robot needs a zenoh network a robot worker can join"),
        (["--validate-on", "robot"], "--validate-on robot needs a zenoh network a robot worker can join"),
        (["--validate-on", "robot", "--evaluate-on", "any"], "run.validate_on compares simulated"),
        (["--robot-timeout", "0"], "--robot-timeout must be positive"),
        (["--validate-every", "0"], "--validate-every must be positive"),
    ],
)
def test_bad_kind_flags_are_one_line_errors(tmp_path, capsys, flags, message):
    assert main(["evolve", *flags, "--out", str(tmp_path / "run")]) == 2  # in this process: no session opens
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "run").exists()


def validations(run_dir) -> list[dict]:
    """validation.jsonl's records; a NaN or Infinity (not standard JSON) fails the test."""
    lines = (run_dir / "validation.jsonl").read_text().splitlines()
    strict = {"parse_constant": lambda c: pytest.fail(f"not standard JSON: {c}")}
    return [json.loads(line, **strict) for line in lines]


def figure_width(tmp_path, run_dir) -> int:
    """The width (px) of ``animat plot RUN``'s figure, run in this process."""
    from matplotlib.image import imread

    assert main(["plot", str(run_dir), "-o", str(tmp_path / "fig.png")]) == 0
    return imread(tmp_path / "fig.png").shape[1]


@pytest.mark.slow
def test_validation_on_a_robot_is_recorded_resumed_and_plotted_and_changes_no_result(
    tmp_path, router, namespace, session, workers, procs, robot
):
    pool(session, namespace, router, workers, procs, robot)
    validate = ["--validate-on", "robot", "--validate-every", "2"]
    evolve_on(tmp_path, router, namespace, "sim", "run", *validate, "--generations", "2")
    assert [v["generation"] for v in validations(tmp_path / "run")] == [0, 1]  # 0 is due, 1 the last
    animat("evolve", "--resume", tmp_path / "run", "--generations", "4")  # on the network it recorded
    assert fitness_columns(tmp_path / "run") == reference(tmp_path, "--generations", "4")
    records = validations(tmp_path / "run")
    assert [v["generation"] for v in records] == [0, 1, 2, 3]  # kept, not redone, and resumed
    best = {r["generation"]: r for r in map(json.loads, (tmp_path / "run/generations.jsonl").open())}
    assert records[0]["sim_distance"] == best[0]["best_distance"]
    for v in records:
        assert v["worker"] == robot and v["best_generation"] <= v["generation"]
        assert 0 < v["wall_time"] < v["round_trip"]
        # the lockstep stand-in robot is the simulator, up to ranges travelling as float32
        assert (v["robot_collided"], v["robot_steps"]) == (v["sim_collided"], v["sim_steps"])
        assert v["robot_distance"] == pytest.approx(v["sim_distance"], abs=1e-5)
    widths = figure_width(tmp_path, tmp_path / "run"), figure_width(tmp_path, tmp_path / "ref")
    assert widths[0] / widths[1] == pytest.approx(1.5, rel=0.05)  # a third panel: the reality gap


@pytest.mark.slow
def test_without_a_robot_worker_validation_gives_up_after_validate_wait(tmp_path, router, namespace, workers):
    workers(1)
    started = time.monotonic()
    validate = ["--validate-on", "robot", "--validate-wait", "2"]
    proc = evolve_on(tmp_path, router, namespace, "sim", "run", *validate)
    assert time.monotonic() - started < 30
    assert "validation: gave up on generations 0 and 2 after 2 s" in proc.stderr, proc.stderr
    assert len(fitness_columns(tmp_path / "run")) == 3
    assert not (tmp_path / "run/validation.jsonl").exists()


def lines_of(proc) -> queue.Queue:
    """The process's stdout lines as they come, without blocking the test."""
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    return lines


def wait_for_line(lines: queue.Queue, text: str, timeout: float = 60) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            break
        if text in line:
            return line
    raise AssertionError(f"no line with {text!r} in {timeout} s")


@pytest.mark.slow
def test_workers_and_monitor_show_a_robots_state_and_trial_progress(router, namespace, session, procs, robot):
    start_chain(procs, router, namespace, robot)
    wait_for_workers(session, namespace, 1)
    flags = ["--connect", router, "--namespace", namespace]
    assert f"{robot}: idle" in animat("workers", *flags).stdout
    monitor = spawn("monitor", *flags)
    procs.append(monitor)
    lines = lines_of(monitor)
    wait_for_line(lines, f"worker {robot}  {robot}: idle")
    combos = np.array(list(itertools.product((1, 2, 3), repeat=5)))
    circling = np.column_stack([combos, np.full(len(combos), 17)])  # circles 0.2 m: never collides
    steps = 100_000  # far longer than the test: robot-stop ends it
    circle = Request(
        circling[None], np.array([0]), Maze.builtin("corridor"), None, Robot(), FuzzySystem(), steps
    )
    payload = encode_request(circle)
    trial = threading.Thread(target=lambda: list(session.get(eval_key(namespace, robot), payload=payload)))
    trial.start()
    try:
        line = wait_for_line(lines, f"worker {robot}  {robot}: running ")
        assert re.search(rf"running \d+/{steps} \(\d+ %\)$", line.rstrip()), line
        (row,) = [json.loads(w) for w in animat("workers", "--json", *flags).stdout.splitlines()]
        assert (row["robot"], row["state"], row["trial_max_steps"]) == (robot, "running", steps)
        table = animat("workers", *flags).stdout
        assert re.search(rf"{robot}: running \d+/{steps} ", table), table
    finally:
        animat("robot-stop", robot, *flags)
        trial.join(timeout=60)
    stop_processes([monitor])


def test_worker_activity_shows_a_robots_name_state_and_trial_progress():
    running = {"kind": "robot", "robot": "r1", "state": "running", "trial_step": 500, "trial_max_steps": 2000}
    assert worker_activity(running) == "r1: running 500/2000 (25 %)"
    assert worker_activity({**running, "state": "resetting"}) == "r1: resetting"
    assert worker_activity({"kind": "robot"}) == "?: ?"
    assert worker_activity({"kind": "sim", "busy": True}) == "busy"
    assert worker_activity({"kind": "sim", "busy": False}) == "idle"
