"""The robot half against ROS 2 itself: rclpy, Fast DDS and ROS's own message packages and type hashes.

ROS's tools are the oracle: rclpy's (de)serialization, the type hashes in
ROS's ``share/<pkg>/<msg|srv>/<Type>.json``, rclpy's graph API, and real
rclpy nodes in real processes (``robot-sim --ros dds``, ``robot-worker --ros
dds``) over DDS confined to this host (tests/conftest.py sets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of the run's own).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ros extra (pip install '.[ros]') is not installed")

from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.qos import QoSCompatibility, ReliabilityPolicy, qos_check_compatible  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import LaserScan, Range  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402
from std_srvs.srv import Empty  # noqa: E402

from shared.fuzzy import FuzzySystem  # noqa: E402
from shared.maze import Maze  # noqa: E402
from shared.protocol import Request, decode_reply, encode_request, eval_key, info_key  # noqa: E402
from shared.ros import messages  # noqa: E402
from shared.rules import random_rule_set  # noqa: E402
from shared.sim import Robot  # noqa: E402
from tests.conftest import wait_for_workers  # noqa: E402
from tests.helpers import animat, spawn  # noqa: E402
from tests.test_robot_chain import start_chain  # noqa: E402

HASHED = [
    messages.TWIST,
    messages.TWIST_STAMPED,
    messages.LASER_SCAN,
    messages.RANGE,
    messages.ODOMETRY,
    messages.BOOL,
    messages.CLOCK,
    messages.EMPTY_SERVICE,
    messages.TF_MESSAGE,
]
"""Every type the project names in an rmw_zenoh key or token."""


def ros_json_hash(msgtype: str) -> str:
    """The hash in ROS's own ``share/<pkg>/<kind>/<Type>.json``: a sourced ROS 2's (AMENT_PREFIX_PATH),
    else the PyPI wheels' (in this environment's prefix)."""
    pkg, kind, name = msgtype.split("/")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p] + [sys.prefix]
    found = [f for p in prefixes if (f := Path(p) / "share" / pkg / kind / f"{name}.json").exists()]
    if not found:  # tf2_msgs: not among Jazzy's PyPI wheels; a sourced ROS 2 has it
        pytest.skip(f"ROS's {pkg} is not installed here")
    path = found[0]
    doc = json.loads(path.read_text())
    (entry,) = [h for h in doc["type_hashes"] if h["type_name"] == msgtype]
    return entry["hash_string"]


@pytest.mark.parametrize("msgtype", HASHED)
def test_every_type_hash_the_project_uses_is_ros_own(msgtype):
    assert messages.type_hash(msgtype) == ros_json_hash(msgtype)


def test_the_module_names_no_hashed_type_left_out():
    public = {k: v for k, v in vars(messages).items() if k.isupper() and not k.startswith("_")}
    names = {v for v in public.values() if isinstance(v, str) and v.count("/") == 2}
    assert names - {messages.EMPTY_REQUEST, messages.EMPTY_RESPONSE} <= set(HASHED)


def test_messages_the_project_encodes_are_what_rclpy_reads():
    tw = deserialize_message(messages.encode(messages.twist(0.1, -0.25), messages.TWIST), Twist)
    assert (tw.linear.x, tw.linear.y, tw.angular.z) == (0.1, 0.0, -0.25)
    ts = deserialize_message(
        messages.encode(messages.twist_stamped(12.5, "base_link", 0.1, 0.3), messages.TWIST_STAMPED),
        TwistStamped,
    )
    assert (ts.header.stamp.sec, ts.header.stamp.nanosec, ts.header.frame_id) == (
        12,
        500_000_000,
        "base_link",
    )
    assert (ts.twist.linear.x, ts.twist.angular.z) == (0.1, 0.3)
    scan = deserialize_message(
        messages.encode(messages.laser_scan(3.25, [1.0, math.inf, 2.0, 0.5], 0.12, 3.5), messages.LASER_SCAN),
        LaserScan,
    )
    assert list(scan.ranges) == [1.0, math.inf, 2.0, 0.5] and scan.header.frame_id == "base_scan"
    assert scan.angle_increment == pytest.approx(math.pi / 2) and scan.range_min == pytest.approx(0.12)
    odom = deserialize_message(
        messages.encode(messages.odometry(3.0, 1.0, -2.0, math.pi / 2, 0.1, -0.25), messages.ODOMETRY),
        Odometry,
    )
    q = odom.pose.pose.orientation
    assert (odom.pose.pose.position.x, odom.pose.pose.position.y) == (1.0, -2.0)
    assert 2 * math.atan2(q.z, q.w) == pytest.approx(math.pi / 2) and odom.child_frame_id == "base_footprint"
    assert deserialize_message(messages.encode(messages.boolean(True), messages.BOOL), Bool).data is True
    clock = deserialize_message(messages.encode(messages.clock(7.000000001), messages.CLOCK), Clock)
    assert (clock.clock.sec, clock.clock.nanosec) == (7, 1)
    rng = deserialize_message(
        messages.encode(messages.range_reading(1.0, 0.7, 0.02, 4.0, "sonar"), messages.RANGE), Range
    )
    assert rng.range == pytest.approx(0.7) and rng.header.frame_id == "sonar"
    for ours, theirs, msgtype in (
        (messages.empty_request(), Empty.Request, messages.EMPTY_REQUEST),
        (messages.empty_response(), Empty.Response, messages.EMPTY_RESPONSE),
    ):  # one byte each way (Fast CDR pads its own to 4)
        assert isinstance(deserialize_message(messages.encode(ours, msgtype), theirs), theirs)
        messages.decode(serialize_message(theirs()), msgtype, "/r1/reset_positions")


def test_messages_rclpy_serializes_as_a_robot_sends_them_decode_in_the_project():
    scan = LaserScan()
    scan.header.stamp.sec, scan.header.stamp.nanosec, scan.header.frame_id = 5, 250_000_000, "base_scan"
    scan.angle_min, scan.angle_increment = 0.0, math.radians(1)
    scan.angle_max = math.radians(359)
    scan.range_min, scan.range_max = 0.12, 3.5
    scan.ranges = [0.0 if i in (0, 45) else 2.0 for i in range(360)]  # LDS-01: 0.0 for no echo
    got = messages.decode(serialize_message(scan), messages.LASER_SCAN, "/r1/scan")
    assert messages.stamp_seconds(got.header.stamp) == 5.25
    d, nearest = messages.scan_readings(got, Robot().sensor_angles, 5.0, "/r1/scan")
    assert d.tolist() == [2.0] * 5 and nearest == 2.0  # no phantom walls
    odom = Odometry()
    odom.pose.pose.position.x, odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = 1.5, 1.0, 0.0
    pose = messages.pose_of(messages.decode(serialize_message(odom), messages.ODOMETRY, "/r1/odom"))
    assert (pose.x, abs(pose.yaw)) == (1.5, pytest.approx(math.pi))
    cmd = TwistStamped()
    cmd.twist.angular.z = -0.5
    assert messages.decode(serialize_message(cmd), messages.TWIST_STAMPED, "c").twist.angular.z == -0.5


# -- a real ROS 2 graph -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def node():
    """An rclpy node of the test's own, spun on a thread: ROS's view of the graph."""
    context = rclpy.Context()
    rclpy.init(context=context)
    n = rclpy.create_node("animat_test_observer", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(n)
    spinning = threading.Thread(target=executor.spin, daemon=True)
    spinning.start()
    yield n
    executor.shutdown(timeout_sec=1.0)
    n.destroy_node()
    context.try_shutdown()


class Commands:
    """Every command an rclpy subscription (deserializing, as a base does) hears on a topic."""

    def __init__(self, node, topic, msgtype=Twist):
        self.samples: list[tuple[float, object]] = []
        self.subscription = node.create_subscription(
            msgtype, topic, lambda m: self.samples.append((time.monotonic(), m)), 10
        )

    def wait_matched(self) -> None:
        """Until a publisher (the worker's) has matched this subscription: DDS discovery takes a moment."""
        wait_until(lambda: self.subscription.get_publisher_count() > 0, 15)

    def twists(self):
        return [(t, m.twist if isinstance(m, TwistStamped) else m) for t, m in self.samples]


def start_dds_chain(procs, router, namespace, robot, sim=("--lockstep",), worker=()):
    """robot-sim and robot-worker, both real ROS 2 nodes over DDS; the worker joins the pool over zenoh."""
    return start_chain(procs, router, namespace, robot, sim, worker, ros="dds")


def request(max_steps: int, seed: int = 0, maze: str = "corridor") -> bytes:
    rules = random_rule_set(np.random.default_rng(seed), 50)
    return encode_request(
        Request(rules[None], np.array([seed]), Maze.builtin(maze), None, Robot(), FuzzySystem(), max_steps)
    )


def ask(session, namespace, worker_id, payload, timeout=60.0):
    """The worker's reply: a result or error string per candidate, or ('retry'|'error', message)."""
    for reply in session.get(eval_key(namespace, worker_id), payload=payload, timeout=timeout):
        if reply.ok is not None:
            return decode_reply(reply.ok.payload.to_bytes(), 1)[0]
        doc = msgpack.unpackb(reply.err.payload.to_bytes())
        return ("retry" if doc.get("retry") else "error", doc["error"])
    raise AssertionError("no reply")


def in_background(f):
    out: list = []
    threading.Thread(target=lambda: out.append(f()), daemon=True).start()
    return out


def wait_until(condition, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)


def generations(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "generations.jsonl").read_text().splitlines()]


def evolve_on_robot(router, namespace, out: Path, generations_: int = 3, maze: str = "corridor"):
    args = ("--algorithm", "mich1", "--maze", maze, "--generations", str(generations_), "--quiet")
    return animat(
        "evolve", *args, "--evaluate-on", "robot", "--connect", router, "--namespace", namespace, "--out", out
    )


def same_run(robot_run: Path, sim_run: Path, n: int | None = None) -> None:
    """The chain's records are the simulator's, up to the ranges travelling as float32."""
    got, want = generations(robot_run), generations(sim_run)
    n = n or len(want)
    assert len(got) == n
    for g, w in zip(got[:n], want[:n]):
        assert (g["best_steps"], g["collided"]) == (w["best_steps"], w["collided"]), (g, w)
        assert g["best_distance"] == pytest.approx(w["best_distance"], abs=1e-5), (g, w)
    a, b = (np.load(r / "generations" / "0000.npy") for r in (robot_run, sim_run))
    np.testing.assert_allclose(a, b, atol=1e-5)


@pytest.mark.slow
def test_mich1_through_a_real_ros2_graph_equals_the_in_process_run(
    tmp_path, router, namespace, robot, session, procs, node
):
    start_dds_chain(procs, router, namespace, robot)
    wait_for_workers(session, namespace, 1)

    # ROS's graph sees the worker and the stand-in as ROS nodes, with the right types and QoS
    def endpoints():
        info = {
            (kind, topic): (
                node.get_publishers_info_by_topic if kind == "pub" else node.get_subscriptions_info_by_topic
            )(f"/{robot}/{topic}")
            for kind, topic in (
                ("pub", "cmd_vel"),
                ("sub", "scan"),
                ("pub", "scan"),
                ("sub", "odom"),
                ("pub", "odom"),
            )
        }
        known = all(e and all(x.node_name != "_NODE_NAME_UNKNOWN_" for x in e) for e in info.values())
        return info if known else None

    wait_until(endpoints, 15)  # DDS discovery takes a moment
    info = endpoints()
    assert info, "ROS's graph never showed the worker's and the stand-in's endpoints"
    (cmd,) = info["pub", "cmd_vel"]
    assert (cmd.node_name, cmd.node_namespace, cmd.topic_type) == (
        "animat_robot_worker", f"/{robot}", "geometry_msgs/msg/Twist"
    )  # fmt: skip
    assert cmd.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    (scan_sub,) = info["sub", "scan"]
    assert (scan_sub.node_name, scan_sub.topic_type) == ("animat_robot_worker", "sensor_msgs/msg/LaserScan")
    assert scan_sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    (scan_pub,) = info["pub", "scan"]  # best effort, as a lidar driver's
    assert (scan_pub.node_name, scan_pub.qos_profile.reliability) == (
        "animat_robot_sim",
        ReliabilityPolicy.BEST_EFFORT,
    )
    (odom_sub,), (odom_pub,) = info["sub", "odom"], info["pub", "odom"]  # a reliable one
    assert (
        odom_sub.topic_type == "nav_msgs/msg/Odometry"
        and odom_pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    )
    for pub, sub in ((scan_pub, scan_sub), (odom_pub, odom_sub)):
        assert qos_check_compatible(pub.qos_profile, sub.qos_profile)[0] != QoSCompatibility.ERROR
    commands = Commands(node, f"/{robot}/cmd_vel")
    commands.wait_matched()
    evolve_on_robot(router, namespace, tmp_path / "robot")
    animat(
        "evolve", "--algorithm", "mich1", "--maze", "corridor", "--generations", "3", "--quiet",
        "--in-process", "--out", tmp_path / "sim",
    )  # fmt: skip
    same_run(tmp_path / "robot", tmp_path / "sim")
    moving = [tw for _, tw in commands.twists() if tw.linear.x > 0]
    assert moving and all(tw.linear.x == pytest.approx(0.1) and abs(tw.angular.z) <= 0.5 for tw in moving)


@pytest.mark.slow
def test_a_run_at_20x_real_time_over_dds_completes(tmp_path, router, namespace, robot, session, procs):
    start_dds_chain(procs, router, namespace, robot, sim=("--rate", "20"))
    wait_for_workers(session, namespace, 1)
    evolve_on_robot(router, namespace, tmp_path / "robot", generations_=2)
    records = generations(tmp_path / "robot")
    assert len(records) == 2 and all(r["best_distance"] > 0.2 for r in records)  # it moved (not lockstep)


@pytest.mark.slow
def test_a_base_that_takes_twist_stamped_only(router, namespace, robot, session, procs, node):
    """ros2_control's diff_drive_controller (Jazzy): TwistStamped on cmd_vel, nothing else."""
    start_dds_chain(procs, router, namespace, robot, sim=("--lockstep", "--cmd-type", "twist-stamped"))
    wait_for_workers(session, namespace, 1)
    kind, message = ask(session, namespace, robot, request(50))
    assert kind == "retry"
    assert f"nothing subscribes to /{robot}/cmd_vel (geometry_msgs/msg/Twist" in message
    procs[-1].send_signal(signal.SIGTERM)
    procs[-1].wait(timeout=20)
    commands = Commands(node, f"/{robot}/cmd_vel", TwistStamped)
    procs.append(
        spawn(
            "robot-worker", "--robot", robot, "--ros", "dds", "--cmd-type", "twist-stamped",
            "--reset", "service:reset_positions", "--connect", router, "--namespace", namespace,
            "--id", robot + "s",
        )
    )  # fmt: skip
    wait_for_workers(session, namespace, 1)
    commands.wait_matched()
    result = ask(session, namespace, robot + "s", request(50))
    assert not isinstance(result, (str, tuple)), result
    assert result.steps == 50 and result.distance > 0.4
    stamped = [m for _, m in commands.samples if m.twist.linear.x > 0]
    assert len(stamped) == 50 and all(m.header.frame_id == "base_link" for m in stamped)
    assert all(m.header.stamp.sec + m.header.stamp.nanosec > 0 for m in stamped[1:])  # the reading's time


@pytest.mark.slow
def test_sigstop_of_a_dds_robot_stops_it_within_stale_and_fails_the_trial(
    router, namespace, robot, session, procs, node
):
    sim, _ = start_dds_chain(procs, router, namespace, robot, worker=("--stale", "0.5"))
    wait_for_workers(session, namespace, 1)
    commands = Commands(node, f"/{robot}/cmd_vel")
    commands.wait_matched()
    outcome = in_background(lambda: ask(session, namespace, robot, request(2000)))
    wait_until(lambda: len(commands.samples) >= 20, 30)
    sim.send_signal(signal.SIGSTOP)
    wait_until(lambda: outcome, 10)
    assert outcome and outcome[0][0] == "retry", outcome  # the robot's fault: the candidate goes again
    assert f"/{robot}/scan is stale" in outcome[0][1] or f"odometry /{robot}/odom is stale" in outcome[0][1]
    time.sleep(1.0)
    twists = commands.twists()
    moving = [t for t, tw in twists if tw.linear.x > 0]
    zero = [t for t, tw in twists if tw.linear.x == 0 and tw.angular.z == 0 and t > moving[-1]]
    assert zero and zero[0] - moving[-1] < 0.5 + 0.2
    sim.send_signal(signal.SIGCONT)


@pytest.mark.slow
def test_robot_stop_and_sigterm_stop_a_dds_robot(router, namespace, robot, session, procs, node):
    _, worker = start_dds_chain(procs, router, namespace, robot, sim=("--rate", "2"))
    wait_for_workers(session, namespace, 1)
    commands = Commands(node, f"/{robot}/cmd_vel")
    commands.wait_matched()
    outcome = in_background(lambda: ask(session, namespace, robot, request(2000)))
    wait_until(lambda: len(commands.samples) >= 5, 30)
    animat("robot-stop", robot, "--connect", router, "--namespace", namespace)
    wait_until(lambda: outcome, 10)
    assert outcome == [("retry", f"robot {robot}: stopped by the operator")]
    time.sleep(0.5)
    last = commands.twists()[-1][1]
    assert (last.linear.x, last.angular.z) == (0, 0)
    animat("robot-ready", robot, "--connect", router, "--namespace", namespace)  # early: kept
    reply = in_background(lambda: ask(session, namespace, robot, request(2000)))
    n = len(commands.samples)
    wait_until(lambda: len(commands.samples) >= n + 5, 30)  # running on the ready sent before it asked
    worker.send_signal(signal.SIGTERM)
    assert worker.wait(timeout=20) == 0
    time.sleep(0.5)
    last = commands.twists()[-1][1]
    assert (last.linear.x, last.angular.z) == (0, 0)
    wait_until(lambda: reply, 10)
    assert reply and reply[0][0] == "retry" and "shutting down" in reply[0][1]


@pytest.mark.slow
@pytest.mark.parametrize("ros", ["bridge", "dds"])
def test_lockstep_equals_the_simulator_on_a_busy_machine(
    tmp_path, router, namespace, robot, session, procs, ros
):
    """Two CPU-bound processes beside the chain; two runs in a row equal --in-process."""
    if ros == "dds":
        start_dds_chain(procs, router, namespace, robot)
    else:
        start_chain(procs, router, namespace, robot)
    wait_for_workers(session, namespace, 1)
    animat(
        "evolve", "--algorithm", "mich1", "--maze", "corridor", "--generations", "3", "--quiet",
        "--in-process", "--out", tmp_path / "sim",
    )  # fmt: skip
    burn = "import time\nt = time.time()\nwhile time.time() - t < 300: pass"  # bounded: 5 min at most
    burners = [subprocess.Popen([sys.executable, "-c", burn]) for _ in range(2)]
    try:
        for k in range(2):
            evolve_on_robot(router, namespace, tmp_path / f"robot{k}", generations_=3)
            same_run(tmp_path / f"robot{k}", tmp_path / "sim")
    finally:
        for b in burners:
            b.kill()
            b.wait()


@pytest.mark.slow
def test_a_robot_in_the_corridor_never_gets_a_warehouse_trial(
    tmp_path, router, namespace, robot, session, procs
):
    _, worker = start_dds_chain(procs, router, namespace, robot, worker=("--arena", "corridor"))
    wait_for_workers(session, namespace, 1)
    doc = msgpack.unpackb(
        next(iter(session.get(info_key(namespace, robot), timeout=5))).ok.payload.to_bytes()
    )
    assert doc["arena"].startswith("corridor")
    run = animat(
        "evolve", "--algorithm", "mich1", "--maze", "warehouse", "--generations", "1",
        "--evaluate-on", "robot", "--wait-workers", "4", "--connect", router, "--namespace", namespace,
        "--out", tmp_path / "w",
        check=False,
    )  # fmt: skip
    assert run.returncode != 0
    assert "warehouse" in run.stderr and "corridor" in run.stderr, run.stderr
    assert info_served(session, namespace, robot) == 0
    kind, message = ask(session, namespace, robot, request(20, maze="warehouse"))  # a misrouted one
    assert kind == "error" and "not in maze warehouse" in message and "refused" in message


def info_served(session, namespace, worker_id) -> int:
    doc = msgpack.unpackb(
        next(iter(session.get(info_key(namespace, worker_id), timeout=5))).ok.payload.to_bytes()
    )
    return int(doc["evaluations"])


class StillRobot:
    """A robot of the test's own on ROS 2, as a driver publishes it: a LaserScan (sensor-data QoS) and
    Odometry at 10 Hz stamped with the node's clock; it subscribes to cmd_vel but never moves."""

    def __init__(self, node, name: str, span_deg: float = 360.0, beams: int = 360):
        from rclpy.qos import qos_profile_sensor_data

        self.node, self.span, self.beams = node, math.radians(span_deg), beams
        self.scan = node.create_publisher(LaserScan, f"/{name}/scan", qos_profile_sensor_data)
        self.odom = node.create_publisher(Odometry, f"/{name}/odom", 10)
        self.commands = Commands(node, f"/{name}/cmd_vel")
        self.timer = node.create_timer(0.1, self.publish)

    def publish(self) -> None:
        now = self.node.get_clock().now().to_msg()
        scan = LaserScan()
        scan.header.stamp, scan.header.frame_id = now, "base_scan"
        full = self.span >= 2 * math.pi
        scan.angle_increment = self.span / self.beams if full else self.span / max(self.beams - 1, 1)
        scan.angle_min = 0.0 if full else -self.span / 2
        scan.angle_max = scan.angle_min + scan.angle_increment * (self.beams - 1)
        scan.range_min, scan.range_max = 0.12, 3.5
        scan.ranges = [2.0] * self.beams
        odom = Odometry()
        odom.header.stamp, odom.header.frame_id, odom.child_frame_id = now, "odom", "base_footprint"
        odom.pose.pose.orientation.w = 1.0
        self.scan.publish(scan)
        self.odom.publish(odom)

    def close(self) -> None:
        self.node.destroy_timer(self.timer)


def worker_on(procs, router, namespace, robot, *extra):
    proc = spawn(
        "robot-worker", "--robot", robot, "--ros", "dds", "--reset", "manual", "--connect", router,
        "--namespace", namespace, "--id", robot, *extra,
    )  # fmt: skip
    procs.append(proc)
    return proc


@pytest.mark.slow
def test_a_scan_that_cannot_serve_the_sensors_is_one_line_naming_the_topic(
    router, namespace, robot, procs, node
):
    still = StillRobot(node, robot, span_deg=90.0, beams=91)  # -45°..+45° only
    try:
        worker = worker_on(procs, router, namespace, robot)
        assert worker.wait(timeout=60) == 2
        err = worker.stderr.read().strip().splitlines()
        assert len(err) == 1, err
        assert err[0].startswith(f"animat: error: topic /{robot}/scan: the scan spans -45.0°..+45.0°")
        assert "no beam within ±3° of the sensor at +90.0°" in err[0]
    finally:
        still.close()


@pytest.mark.slow
def test_a_base_that_never_moves_is_reported_and_a_bad_scan_mid_trial_stops_it(
    router, namespace, robot, session, procs, node
):
    still = StillRobot(node, robot)
    try:
        worker_on(procs, router, namespace, robot, "--stale", "2")
        wait_for_workers(session, namespace, 1)
        still.commands.wait_matched()
        session.put(f"{namespace}/robot/{robot}/ready", b"")  # --reset manual: the operator says go
        kind, outcome = ask(session, namespace, robot, request(2000))
        assert kind == "retry"
        assert f"odometry /{robot}/odom has not moved in 20 steps while /{robot}/cmd_vel" in outcome
        assert "(geometry_msgs/msg/Twist" in outcome and "does not obey it" in outcome
        time.sleep(0.5)
        last = still.commands.twists()[-1][1]
        assert (last.linear.x, last.angular.z) == (0, 0)
        # a scan that turns bad mid-trial (a driver restarted narrower): one line naming it, robot stopped
        session.put(f"{namespace}/robot/{robot}/ready", b"")
        reply = in_background(lambda: ask(session, namespace, robot, request(2000)))
        n = len(still.commands.samples)
        wait_until(lambda: len(still.commands.samples) >= n + 3, 10)
        still.span, still.beams = math.radians(60), 61
        wait_until(lambda: reply, 10)
        assert reply and reply[0][0] == "retry", reply
        assert reply[0][1].startswith(f"robot {robot}: topic /{robot}/scan: the scan spans -30.0°"), reply
        time.sleep(0.5)
        last = still.commands.twists()[-1][1]
        assert (last.linear.x, last.angular.z) == (0, 0)
    finally:
        still.close()
