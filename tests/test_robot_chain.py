"""The whole robot chain in real processes over a real router: robot-sim, robot-worker, a coordinator."""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time

import msgpack
import numpy as np
import pytest

from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.protocol import Request, decode_reply, encode_request, eval_key, info_key
from shared.ros import messages, names
from shared.rules import random_rule_set
from shared.sim import Robot
from tests import ros_cdr
from tests.conftest import wait_for_workers
from tests.helpers import animat, spawn

pytestmark = pytest.mark.slow


def start_chain(procs, router, namespace, robot, sim=("--lockstep",), worker=(), ros="bridge"):
    """robot-sim and robot-worker (reset by the simulator's service); the worker's id is ``robot``.
    With ``ros`` dds both are ROS 2 nodes over DDS, the stand-in on no zenoh network at all."""
    net = () if ros == "dds" else ("--connect", router)
    sim_proc = spawn("robot-sim", "--robot", robot, "--maze", "corridor", "--ros", ros, *net, *sim)
    procs.append(sim_proc)
    assert "robot-sim" in sim_proc.stdout.readline(), sim_proc.stderr.read()
    worker_proc = spawn(
        "robot-worker",
        "--robot",
        robot,
        "--ros",
        ros,
        "--reset",
        "service:reset_positions",
        "--connect",
        router,
        "--namespace",
        namespace,
        "--id",
        robot,
        *worker,
    )
    procs.append(worker_proc)
    return sim_proc, worker_proc


def request(max_steps: int, seed: int = 0) -> bytes:
    rules = random_rule_set(np.random.default_rng(seed), 50)
    return encode_request(
        Request(
            rules[None], np.array([seed]), Maze.builtin("corridor"), None, Robot(), FuzzySystem(), max_steps
        )
    )


def evaluate(session, namespace, worker_id, payload, timeout=60.0):
    """The candidate's outcome, or the robot's retryable failure as its one-line message."""
    for reply in session.get(eval_key(namespace, worker_id), payload=payload, timeout=timeout):
        if reply.ok is None:
            doc = msgpack.unpackb(reply.err.payload.to_bytes())
            assert doc["retry"] is True, doc  # a robot's failure is never the candidate's
            return doc["error"]
        return decode_reply(reply.ok.payload.to_bytes(), 1)[0]
    raise AssertionError("no reply")


def info(session, namespace, worker_id) -> dict:
    for reply in session.get(info_key(namespace, worker_id), timeout=5):
        return msgpack.unpackb(reply.ok.payload.to_bytes())
    raise AssertionError("no info reply")


class Recorder:
    """Keep (arrival time, payload, attachment) of every sample on a key."""

    def __init__(self, session, key):
        self.samples = []
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        att = sample.attachment.to_bytes() if sample.attachment is not None else None
        self.samples.append((time.monotonic(), sample.payload.to_bytes(), att))


def test_mich1_through_lockstep_robot_sim_equals_the_in_process_run(
    tmp_path, router, namespace, robot, session, procs
):
    start_chain(procs, router, namespace, robot)
    wait_for_workers(session, namespace, 1)
    args = ("--algorithm", "mich1", "--maze", "corridor", "--generations", "3", "--quiet")
    animat(
        "evolve",
        *args,
        "--evaluate-on",
        "robot",
        "--connect",
        router,
        "--namespace",
        namespace,
        "--out",
        tmp_path / "robot",
    )
    animat("evolve", *args, "--in-process", "--out", tmp_path / "sim")
    robot_gens, sim_gens = (
        [json.loads(line) for line in (tmp_path / d / "generations.jsonl").read_text().splitlines()]
        for d in ("robot", "sim")
    )
    assert len(robot_gens) == 3
    # generation 0: the same trial, up to ranges travelling as float32
    assert robot_gens[0]["best_steps"] == sim_gens[0]["best_steps"]
    assert robot_gens[0]["collided"] == sim_gens[0]["collided"]
    assert robot_gens[0]["best_distance"] == pytest.approx(sim_gens[0]["best_distance"], abs=1e-6)
    got, want = (np.load(tmp_path / d / "generations" / "0000.npy") for d in ("robot", "sim"))
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_a_run_against_robot_sim_at_20x_real_time_completes(
    tmp_path, router, namespace, robot, session, procs
):
    start_chain(procs, router, namespace, robot, sim=("--rate", "20"))
    wait_for_workers(session, namespace, 1)
    config = tmp_path / "short.toml"
    config.write_text("[trial]\nmax_steps = 100\n")
    animat(
        "evolve",
        "--algorithm",
        "mich1",
        "--maze",
        "corridor",
        "--generations",
        "2",
        "--config",
        config,
        "--evaluate-on",
        "robot",
        "--connect",
        router,
        "--namespace",
        namespace,
        "--out",
        tmp_path / "run",
        "--quiet",
    )
    records = (tmp_path / "run" / "generations.jsonl").read_text().splitlines()
    assert len(records) == 2 and all(
        json.loads(r)["best_distance"] > 0.2 for r in records
    )  # it moved (the 20x clock is not lockstep)


def test_sigstop_on_robot_sim_stops_the_robot_within_stale_and_fails_the_trial(
    router, namespace, robot, session, procs
):
    sim, _ = start_chain(procs, router, namespace, robot, worker=("--stale", "0.5"))
    wait_for_workers(session, namespace, 1)
    cmds = Recorder(session, f"{robot}/cmd_vel")
    outcome = []
    threading.Thread(
        target=lambda: outcome.append(evaluate(session, namespace, robot, request(2000)))
    ).start()
    deadline = time.monotonic() + 30
    while len(cmds.samples) < 20 and time.monotonic() < deadline:
        time.sleep(0.01)
    status = info(session, namespace, robot)
    assert status["robot"] == robot and status["state"] == "running" and status["kind"] == "robot"
    assert status["trial_max_steps"] == 2000 and 0 < status["trial_step"] <= 2000
    sim.send_signal(signal.SIGSTOP)
    stopped = time.monotonic()
    while not outcome and time.monotonic() < stopped + 10:
        time.sleep(0.01)
    assert outcome and isinstance(outcome[0], str), outcome
    assert (
        f"range data /{robot}/scan is stale" in outcome[0] or f"odometry /{robot}/odom is stale" in outcome[0]
    )
    time.sleep(1.0)  # the reply and the Twist travel apart: let the Twist arrive too
    twists = [(t, ros_cdr.Twist.deserialize(data)) for t, data, _ in cmds.samples]
    moving = [t for t, tw in twists if tw.linear.x > 0]
    zero = [t for t, tw in twists if tw.linear.x == 0 and tw.angular.z == 0 and t > moving[-1]]
    assert zero, "no zero Twist after the robot went silent"
    assert zero[0] - moving[-1] < 0.5 + 0.2  # the last command followed the last reading at once
    sim.send_signal(signal.SIGCONT)


@pytest.mark.parametrize("ros", ["bridge", "rmw"])
def test_messages_on_the_wire_read_by_pycdr2(router, namespace, robot, session, procs, ros):
    start_chain(procs, router, namespace, robot, ros=ros)
    wait_for_workers(session, namespace, 1)
    name = f"/{robot}/"
    domain = int(os.environ["ROS_DOMAIN_ID"])  # the run's own (tests/conftest.py); rmw_zenoh honours it too
    keys = {
        t: names.data_key(ros, name + t, m, domain)
        for t, m in (("cmd_vel", messages.TWIST), ("scan", messages.LASER_SCAN), ("odom", messages.ODOMETRY))
    }
    rec = {t: Recorder(session, k) for t, k in keys.items()}
    result = evaluate(session, namespace, robot, request(60, seed=5))
    assert not isinstance(result, str), result
    time.sleep(0.3)
    twists = [ros_cdr.Twist.deserialize(d) for _, d, _ in rec["cmd_vel"].samples]
    odoms = [ros_cdr.Odometry.deserialize(d) for _, d, _ in rec["odom"].samples]
    scans = [ros_cdr.LaserScan.deserialize(d) for _, d, _ in rec["scan"].samples]
    moving = [tw for tw in twists if tw.linear.x > 0]
    assert len(moving) == result.steps and all(tw.linear.x == pytest.approx(0.1) for tw in moving)
    assert all(abs(tw.angular.z) <= 0.5 for tw in moving)
    assert len(scans[-1].ranges) == 360 and scans[-1].range_max == 5.0
    # the signs: a counter-clockwise (positive) angular.z turns the robot counter-clockwise
    turns = np.angle(np.exp(1j * np.diff(result.trajectory[:, 2].astype(float))))
    np.testing.assert_allclose(turns, [tw.angular.z * 0.1 for tw in moving[1:]], atol=1e-5)
    assert any(abs(t) > 1e-3 for t in turns)
    assert all(o.header.frame_id == "odom" and o.child_frame_id == "base_footprint" for o in odoms)
    if ros == "rmw":
        tokens = [
            str(r.ok.key_expr) for r in session.liveliness().get(f"@ros2_lv/{domain}/**", timeout=2) if r.ok
        ]
        mine = [t.split("/") for t in tokens if f"%{robot}" in t]
        kinds = {(c[8], c[5], c[9]) for c in mine if len(c) > 9}
        assert ("animat_robot_worker", "MP", f"%{robot}%cmd_vel") in kinds
        assert {("animat_robot_worker", "MS", f"%{robot}%{t}") for t in ("scan", "odom")} <= kinds
        assert ("animat_robot_sim", "MP", f"%{robot}%scan") in kinds
        assert ("animat_robot_sim", "SS", f"%{robot}%reset_positions") in kinds
        publisher = next(t for t in tokens if f"/MP/%/%{robot}/animat_robot_worker/" in t)
        seqs = [names.read_attachment(a) for _, _, a in rec["cmd_vel"].samples]
        assert [s for s, _, _ in seqs] == list(range(seqs[0][0], seqs[0][0] + len(seqs)))
        assert all(gid == names.gid(publisher) for _, _, gid in seqs)
        assert all(abs(ts / 1e9 - time.time()) < 60 for _, ts, _ in seqs)
    else:
        assert all(a is None for _, _, a in rec["cmd_vel"].samples)


def test_a_worker_waits_for_its_robot_saying_which_topic_then_joins(router, namespace, robot, session, procs):
    worker = spawn(
        "robot-worker",
        "--robot",
        robot,
        "--reset",
        "service:reset_positions",
        "--connect",
        router,
        "--namespace",
        namespace,
        "--id",
        robot,
    )
    procs.append(worker)
    line = worker.stdout.readline()
    assert f"waiting for /{robot}/scan (sensor_msgs/msg/LaserScan, zenoh key {robot}/scan)" in line
    time.sleep(1)
    assert not [r for r in session.liveliness().get(f"{namespace}/alive/worker/**", timeout=1) if r.ok]
    procs.append(
        spawn("robot-sim", "--robot", robot, "--maze", "corridor", "--lockstep", "--connect", router)
    )
    wait_for_workers(session, namespace, 1, timeout=30)


def test_malformed_cdr_fails_the_trial_naming_the_topic_and_stops_the_robot(
    router, namespace, robot, session, procs
):
    sim, _ = start_chain(procs, router, namespace, robot, worker=("--stale", "3"))
    wait_for_workers(session, namespace, 1)
    cmds = Recorder(session, f"{robot}/cmd_vel")
    outcome = []
    threading.Thread(
        target=lambda: outcome.append(evaluate(session, namespace, robot, request(2000)))
    ).start()
    deadline = time.monotonic() + 30
    while len(cmds.samples) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    sim.send_signal(signal.SIGSTOP)
    time.sleep(0.1)
    session.put(f"{robot}/scan", b"\x00\x01\x00\x00garbage")
    while not outcome and time.monotonic() < deadline:
        time.sleep(0.01)
    assert outcome and outcome[0] == (
        f"robot {robot}: topic /{robot}/scan: 11 bytes are not a sensor_msgs/msg/LaserScan in CDR "
        "(SerdeError)"
    )
    time.sleep(0.5)  # the Twist may arrive after the reply
    last = ros_cdr.Twist.deserialize(cmds.samples[-1][1])
    assert (last.linear.x, last.angular.z) == (0, 0)


def test_robot_stop_stops_the_robot_and_its_trial(router, namespace, robot, session, procs):
    start_chain(procs, router, namespace, robot, sim=("--rate", "2"))  # a trial of ~7 s: time to stop it
    wait_for_workers(session, namespace, 1)
    cmds = Recorder(session, f"{robot}/cmd_vel")
    outcome = []
    threading.Thread(
        target=lambda: outcome.append(evaluate(session, namespace, robot, request(2000)))
    ).start()
    deadline = time.monotonic() + 30
    while len(cmds.samples) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    stopping = time.monotonic()
    animat("robot-stop", robot, "--connect", router, "--namespace", namespace)
    while not outcome and time.monotonic() < deadline:
        time.sleep(0.01)
    assert outcome == [f"robot {robot}: stopped by the operator"]
    time.sleep(0.5)  # the Twist may arrive after the reply
    twists = [(t, ros_cdr.Twist.deserialize(data)) for t, data, _ in cmds.samples]
    after = [(m.linear.x, m.angular.z) for t, m in twists if t >= stopping]
    assert after and after[after.index((0, 0)) :] == [(0, 0)] * len(after[after.index((0, 0)) :])
    # the next trial waits for the operator, whatever --reset says
    nxt = []
    threading.Thread(target=lambda: nxt.append(evaluate(session, namespace, robot, request(20)))).start()
    time.sleep(1.0)
    assert not nxt and info(session, namespace, robot)["state"] == "resetting"
    animat("robot-ready", robot, "--connect", router, "--namespace", namespace)
    while not nxt and time.monotonic() < deadline + 30:
        time.sleep(0.01)
    assert nxt and not isinstance(nxt[0], str) and 0 < nxt[0].steps <= 20  # 20 steps of its clock


def test_a_wrong_topic_name_is_said_and_keeps_the_worker_out(router, namespace, robot, session, procs):
    procs.append(
        spawn("robot-sim", "--robot", robot, "--maze", "corridor", "--lockstep", "--connect", router)
    )
    worker = spawn(
        "robot-worker",
        "--robot",
        robot,
        "--odom",
        "odometry",
        "--connect",
        router,
        "--namespace",
        namespace,
        "--id",
        robot,
    )
    procs.append(worker)
    want = f"waiting for /{robot}/odometry (nav_msgs/msg/Odometry, zenoh key {robot}/odometry)"
    lines = [worker.stdout.readline()]
    if want not in lines[0]:  # the scan may not have come within the first second either
        lines.append(worker.stdout.readline())
    assert want in lines[-1], lines
    time.sleep(1)
    assert not [r for r in session.liveliness().get(f"{namespace}/alive/worker/**", timeout=1) if r.ok]


def test_sigterm_mid_trial_stops_the_robot_and_hands_the_request_back(
    router, namespace, robot, session, procs
):
    _, worker = start_chain(procs, router, namespace, robot, sim=("--rate", "5"))
    wait_for_workers(session, namespace, 1)
    cmds = Recorder(session, f"{robot}/cmd_vel")
    replies = []
    threading.Thread(
        target=lambda: replies.extend(
            session.get(eval_key(namespace, robot), payload=request(2000), timeout=60)
        )
    ).start()
    deadline = time.monotonic() + 30
    while len(cmds.samples) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    worker.send_signal(signal.SIGTERM)
    assert worker.wait(timeout=20) == 0
    time.sleep(0.5)  # the Twist may arrive after the reply
    last = ros_cdr.Twist.deserialize(cmds.samples[-1][1])
    assert (last.linear.x, last.angular.z) == (0, 0)
    while not replies and time.monotonic() < deadline:
        time.sleep(0.01)
    assert replies and replies[0].err is not None
    doc = msgpack.unpackb(replies[0].err.payload.to_bytes())
    assert doc["retry"] is True and "shutting down" in doc["error"]


def test_robot_sim_stops_its_base_when_cmd_vel_goes_silent(router, robot, session, procs):
    procs.append(
        spawn("robot-sim", "--robot", robot, "--maze", "warehouse", "--rate", "10", "--connect", router)
    )
    assert "robot-sim" in procs[-1].stdout.readline()
    odom = Recorder(session, f"{robot}/odom")
    time.sleep(0.5)
    session.put(f"{robot}/cmd_vel", messages.encode(messages.twist(0.1, 0.0), messages.TWIST))
    time.sleep(1.5)  # 15 s of its clock
    xs = [ros_cdr.Odometry.deserialize(d).pose.pose.position.x for _, d, _ in odom.samples]
    assert 0.03 <= xs[-1] <= 0.07  # about 0.5 s at 0.1 m/s, then stopped
    assert xs[-1] == xs[-20]


def test_range_topics_and_a_bumper(router, namespace, robot, session, procs):
    """Five sensor_msgs/msg/Range topics and a std_msgs/msg/Bool bumper, from a robot made here."""
    from shared.fuzzy import FuzzyController
    from worker.robot.trial import Limits, command

    topics = ["front", "l45", "l90", "r45", "r90"]
    readings = [1.0, 2.0, 3.0, 4.0, math.inf]  # inf: nothing in range, read as 5 m
    state = {"step": 0, "stop": False}
    lock = threading.Lock()

    def publish():
        with lock:
            n = state["step"]
            t = 10.0 + 0.1 * n
            session.put(
                f"{robot}/odom", messages.encode(messages.odometry(t, 0.01 * n, 0.0, 0.0), messages.ODOMETRY)
            )
            session.put(f"{robot}/bumper", messages.encode(messages.boolean(n >= 10), messages.BOOL))
            for topic, r in zip(topics, readings):
                msg = messages.range_reading(t, r, 0.02, 4.5, topic)
                session.put(f"{robot}/{topic}", messages.encode(msg, messages.RANGE))

    def on_cmd(sample):
        tw = ros_cdr.Twist.deserialize(sample.payload.to_bytes())
        if tw.linear.x > 0:
            with lock:
                state["step"] += 1
            publish()

    sub = session.declare_subscriber(f"{robot}/cmd_vel", on_cmd)
    threading.Thread(
        target=lambda: [publish() or time.sleep(0.1) for _ in range(300) if not state["stop"]], daemon=True
    ).start()
    cmds = Recorder(session, f"{robot}/cmd_vel")
    worker = spawn(
        "robot-worker",
        "--robot",
        robot,
        "--ranges",
        ",".join(topics),
        "--bumper",
        "bumper",
        "--connect",
        router,
        "--namespace",
        namespace,
        "--id",
        robot,
        "--stale",
        "2",
    )
    procs.append(worker)
    wait_for_workers(session, namespace, 1)
    rules = random_rule_set(np.random.default_rng(4), 50)
    payload = encode_request(
        Request(rules[None], np.array([0]), Maze.builtin("corridor"), None, Robot(), FuzzySystem(), 100)
    )
    outcome = []
    threading.Thread(target=lambda: outcome.append(evaluate(session, namespace, robot, payload))).start()
    time.sleep(1.0)
    assert info(session, namespace, robot)["state"] == "resetting"  # --reset manual waits for the operator
    session.put(f"{namespace}/robot/{robot}/ready", b"")
    deadline = time.monotonic() + 30
    while not outcome and time.monotonic() < deadline:
        time.sleep(0.01)
    state["stop"] = True
    sub.undeclare()
    result = outcome[0]
    assert not isinstance(result, str), result
    assert (result.steps, result.collided) == (10, True) and result.distance == pytest.approx(0.1)
    d = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    ctl = FuzzyController(rules)
    v, w = command(float(ctl.steer(d)), Robot(), Limits())
    moving = [ros_cdr.Twist.deserialize(p) for _, p, _ in cmds.samples]
    moving = [tw for tw in moving if tw.linear.x > 0]
    assert len(moving) == 10 and all((tw.linear.x, tw.angular.z) == (v, w) for tw in moving)
    strengths = ctl.strengths(d)
    np.testing.assert_allclose(result.activity, 10 * np.where(strengths >= 0.01, strengths, 0), rtol=1e-12)


def test_a_laser_mounted_turned_is_placed_from_tf_static(router, namespace, robot, session, procs):
    """robot-sim --laser-yaw publishes its scan in the turned laser frame and the turn on /tf_static."""
    from shared.sim import run_trial

    _, worker = start_chain(procs, router, namespace, robot, sim=("--lockstep", "--laser-yaw", "0.7"))
    wait_for_workers(session, namespace, 1)
    assert "laser yaw +0.700 rad (base_link -> base_scan on /tf_static)" in worker.stdout.readline()
    rules = random_rule_set(np.random.default_rng(0), 50)
    got = evaluate(session, namespace, robot, request(300))
    want = run_trial(rules, Maze.builtin("corridor"), max_steps=300)
    assert (got.steps, got.collided) == (want.steps, want.collided)
    assert got.distance == pytest.approx(want.distance, abs=1e-5)
    # the same robot read as if its laser were aligned: another trial
    procs.append(
        spawn(
            "robot-worker", "--robot", robot, "--reset", "service:reset_positions", "--laser-yaw", "0",
            "--connect", router, "--namespace", namespace, "--id", robot + "a",
        )
    )  # fmt: skip
    wait_for_workers(session, namespace, 2)
    aligned = evaluate(session, namespace, robot + "a", request(300))
    assert abs(aligned.distance - want.distance) > 1e-3 or aligned.steps != want.steps


def test_a_robot_run_outlives_a_stopped_robot_bad_bytes_and_operator_stops(
    tmp_path, router, namespace, robot, session, procs
):
    """A 5 s SIGSTOP of the robot, a 1 s burst of bad bytes on scan and odom, three robot-stops
    (each then made ready): the run finishes, every trial a robot trial, as the simulator's run."""
    sim, _ = start_chain(procs, router, namespace, robot, worker=("--stale", "0.5"))
    wait_for_workers(session, namespace, 1)
    config = tmp_path / "short.toml"
    config.write_text("[trial]\nmax_steps = 600\n")
    args = ("--algorithm", "mich1", "--maze", "corridor", "--generations", "24", "--config", config)
    run = tmp_path / "robot"
    coordinator = spawn(
        "evolve", *args, "--evaluate-on", "robot", "--connect", router, "--namespace", namespace, "--out", run
    )
    procs.append(coordinator)
    net = ("--connect", router, "--namespace", namespace)
    deadline = time.monotonic() + 60
    while not (run / "generations.jsonl").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    sim.send_signal(signal.SIGSTOP)
    time.sleep(5)
    sim.send_signal(signal.SIGCONT)
    time.sleep(1)
    burst = time.monotonic() + 1
    while time.monotonic() < burst:
        session.put(f"{robot}/scan", b"\x00\x01\x00\x00garbage")
        session.put(f"{robot}/odom", b"\x00\x01\x00\x00garbage")
        time.sleep(0.01)
    for _ in range(3):
        time.sleep(0.7)
        animat("robot-stop", robot, *net)
        time.sleep(0.3)
        animat("robot-ready", robot, *net)
    _, err = coordinator.communicate(timeout=120)
    assert coordinator.returncode == 0, err
    animat("evolve", *args, "--in-process", "--quiet", "--out", tmp_path / "sim")
    robot_gens, sim_gens = (
        [json.loads(line) for line in (tmp_path / d / "generations.jsonl").read_text().splitlines()]
        for d in ("robot", "sim")
    )
    assert [g["evaluated_by"] for g in robot_gens] == [{robot: 1}] * 24, err
    served = info(session, namespace, robot)
    assert served["evaluations"] == 24 and served["requests"] >= 24 + 2  # trials failed and were redone
    assert "quarantined" not in err and "in-process" not in err
    assert [g["best_steps"] for g in robot_gens] == [g["best_steps"] for g in sim_gens]
    want = [g["best_distance"] for g in sim_gens]
    assert [g["best_distance"] for g in robot_gens] == pytest.approx(want, abs=1e-6)
