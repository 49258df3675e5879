"""The robot worker's pure parts: ROS 2 messages, rmw_zenoh names, beam picking, the control loop."""

from __future__ import annotations

import math
import signal
import sys
import time

import numpy as np
import pytest
import xxhash
import zenoh

from shared import zenoh_config
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.ros import messages, names
from shared.rules import random_rule_set
from shared.sim import Robot, drive, run_trial
from tests import ros_cdr
from tests.helpers import animat
from worker.robot.link import RosLink, ServiceError
from worker.robot.standin import relative
from worker.robot.trial import Limits, RobotTrial, command


def test_a_clockwise_theta_is_a_negative_angular_z_read_by_a_second_cdr_library():
    v, w = command(math.pi / 2, Robot(), Limits())
    twist = ros_cdr.Twist.deserialize(messages.encode(messages.twist(v, w), messages.TWIST))
    assert twist.linear.x == pytest.approx(0.1)
    assert twist.angular.z == pytest.approx(-0.25)  # −ω_max θ/π: clockwise is negative in ROS
    assert (twist.linear.y, twist.linear.z, twist.angular.x, twist.angular.y) == (0, 0, 0, 0)
    assert command(-math.pi, Robot(), Limits())[1] == pytest.approx(0.5)


def test_commands_are_clamped():
    assert command(math.pi, Robot(speed=0.5), Limits(max_speed=0.2, max_turn_rate=0.1)) == (0.2, -0.1)
    assert command(-math.pi, Robot(), Limits(max_turn_rate=0.1)) == (0.1, 0.1)


def test_scan_and_odometry_read_by_a_second_cdr_library():
    scan = ros_cdr.LaserScan.deserialize(
        messages.encode(messages.laser_scan(12.5, [1.0, np.inf, 2.0, 3.0], 0.05, 5.0), messages.LASER_SCAN)
    )
    assert (scan.header.stamp.sec, scan.header.stamp.nanosec) == (12, 500_000_000)
    assert scan.angle_min == 0 and scan.angle_increment == pytest.approx(math.pi / 2)
    assert list(scan.ranges) == [1.0, math.inf, 2.0, 3.0]
    assert (scan.range_min, scan.range_max) == (pytest.approx(0.05), 5.0)
    odom = ros_cdr.Odometry.deserialize(
        messages.encode(messages.odometry(3.0, 1.0, -2.0, math.pi / 2, 0.1, -0.25), messages.ODOMETRY)
    )
    assert odom.header.frame_id == "odom" and odom.child_frame_id == "base_footprint"
    q = odom.pose.pose.orientation
    assert (odom.pose.pose.position.x, odom.pose.pose.position.y) == (1.0, -2.0)
    assert 2 * math.atan2(q.z, q.w) == pytest.approx(math.pi / 2)  # counter-clockwise yaw
    assert (odom.twist.twist.linear.x, odom.twist.twist.angular.z) == (0.1, -0.25)


def _scan(ranges, angle_min, increment, range_min=0.12, range_max=3.5):
    ranges = np.asarray(ranges, dtype=np.float32)
    return messages.STORE.types[messages.LASER_SCAN](
        header=messages.STORE.types["std_msgs/msg/Header"](stamp=messages.stamp(0), frame_id="base_scan"),
        angle_min=angle_min,
        angle_max=angle_min + increment * (len(ranges) - 1),
        angle_increment=increment,
        time_increment=0.0,
        scan_time=0.0,
        range_min=range_min,
        range_max=range_max,
        ranges=ranges,
        intensities=np.zeros(0, dtype=np.float32),
    )


def test_beams_without_an_echo_are_no_phantom_walls():
    # TurtleBot3's LDS-01: 360 beams from 0 counter-clockwise, 0.0 where no echo came back
    ranges = np.full(360, 2.0)
    ranges[[0, 45]] = 0.0  # no echo ahead and at left45
    d, nearest = messages.scan_readings(_scan(ranges, 0.0, math.radians(1)), SENSORS, 5.0, "/r1/scan")
    assert d.tolist() == [2.0, 2.0, 2.0, 2.0, 2.0] and nearest == 2.0  # the neighbours, not range_min
    ranges[:] = 0.0  # nothing echoes at all: open space
    d, nearest = messages.scan_readings(_scan(ranges, 0.0, math.radians(1)), SENSORS, 5.0, "/r1/scan")
    assert d.tolist() == [5.0] * 5 and nearest == 5.0


SENSORS = Robot().sensor_angles


def _true_range(base_angle):
    """The test's world: a distance (m) for every direction of the base (rad)."""
    return 1.0 + 0.5 * math.sin(3 * base_angle) + 0.1 * math.cos(base_angle)


@pytest.mark.parametrize("yaw", [0.0, 0.5, -2.0])
@pytest.mark.parametrize("clockwise", [False, True])
def test_a_rotated_clockwise_scanner_with_dropouts_reads_what_the_geometry_says(yaw, clockwise):
    n = 720
    step = -2 * math.pi / n if clockwise else 2 * math.pi / n
    start = 3.0  # any angle_min
    beam_base = [start + yaw + i * step for i in range(n)]  # each beam's direction on the base
    ranges = [_true_range(a) for a in beam_base]
    off = [[abs(math.remainder(a - s, math.tau)) for a in beam_base] for s in SENSORS]
    nearest_beam = [min(range(n), key=o.__getitem__) for o in off]
    bad = [0.0, float("nan"), float("inf"), -float("inf"), 9.0]  # no return, as the message defines it
    for k, b in zip(nearest_beam, bad):
        ranges[k] = b
    for i in range(n):  # the left90 sensor's whole window is dropouts
        if off[2][i] <= math.radians(3):
            ranges[i] = 0.0
    scan = _scan(ranges, start, step, 0.12, 3.5)
    d, nearest = messages.scan_readings(scan, SENSORS, 5.0, "/r1/scan", math.radians(3), yaw)
    for s, (o, got) in enumerate(zip(off, d)):
        if s == 2:
            assert got == 5.0  # nothing valid in the window: nothing seen
            continue
        valid = [i for i in range(n) if 0.12 <= ranges[i] <= 3.5 and o[i] <= math.radians(3)]
        want = ranges[min(valid, key=o.__getitem__)]  # the valid beam nearest the sensor's angle
        assert got == pytest.approx(want, abs=1e-6)
        assert got == pytest.approx(_true_range(SENSORS[s]), abs=0.02)  # half a degree off at most
    assert nearest == pytest.approx(min(r for r in ranges if 0.12 <= r <= 3.5), abs=1e-6)


def test_a_scan_that_misses_a_sensor_or_disagrees_with_itself_is_a_one_line_error():
    half = _scan(np.full(181, 1.0), -math.pi / 4, math.radians(0.5))  # -45°..+45° ahead only
    with pytest.raises(
        messages.MessageError,
        match=r"^topic /r1/scan: the scan spans -45.0°..\+45.0°.*"
        r"no beam within ±3° of the sensor at \+90.0°",
    ):
        messages.scan_readings(half, SENSORS, 5.0, "/r1/scan", math.radians(3))
    bad = _scan(np.full(360, 1.0), 0.0, math.radians(1))
    bad.angle_max = math.radians(180)
    with pytest.raises(messages.MessageError, match=r"^topic /r1/scan: LaserScan has 360 ranges but"):
        messages.scan_readings(bad, SENSORS, 5.0, "/r1/scan")
    with pytest.raises(messages.MessageError, match=r"^topic /r1/scan: LaserScan with 0 beams"):
        messages.scan_readings(_scan([], 0.0, 0.1), SENSORS, 5.0, "/r1/scan")


def test_a_range_reading_as_rep_117_defines_it():
    r = messages.range_reading(0.0, 1.0, 0.02, 4.0, "sonar")
    assert messages.range_distance(r, 5.0) == pytest.approx(1.0)
    for value, want in ((-math.inf, 0.02), (math.inf, 5.0), (math.nan, 5.0), (0.0, 5.0), (4.5, 5.0)):
        r.range = value
        assert messages.range_distance(r, 5.0) == pytest.approx(want)


def test_malformed_cdr_is_a_one_line_error_naming_the_topic():
    with pytest.raises(messages.MessageError, match=r"^topic /r1/scan: 7 bytes are not a sensor_msgs"):
        messages.decode(b"\x00\x01\x00\x00abc", messages.LASER_SCAN, "/r1/scan")


def test_the_empty_service_is_one_byte_and_hashes_like_a_service():
    data = messages.encode(messages.empty_request(), messages.EMPTY_REQUEST)
    assert data == b"\x00\x01\x00\x00\x00"
    assert messages.type_hash(messages.EMPTY_SERVICE).startswith("RIHS01_")


def test_rmw_zenoh_keys_tokens_and_attachment():
    assert names.data_key("bridge", "/r1/cmd_vel", messages.TWIST) == "r1/cmd_vel"
    assert names.data_key("rmw", "/r1/cmd_vel", messages.TWIST, domain=3) == (
        "3/r1/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    )
    token = names.entity_token("MP", 0, "a1b2", 0, 4, "r1", "node", "/r1/cmd_vel", messages.TWIST)
    chunks = token.split("/")
    assert chunks[:9] == ["@ros2_lv", "0", "a1b2", "0", "4", "MP", "%", "%r1", "node"]
    assert chunks[9:12] == [
        "%r1%cmd_vel",
        "geometry_msgs::msg::dds_::Twist_",
        messages.type_hash(messages.TWIST),
    ]
    assert chunks[12] == "::,10:,:,:,,"  # reliable, volatile, keep last 10, as rmw_zenoh writes it
    assert names.node_token(0, "a1b2", 0, "r1", "node") == "@ros2_lv/0/a1b2/0/0/NN/%/%r1/node"
    gid = names.gid(token)
    h = xxhash.xxh3_128(token.encode()).intdigest()
    assert gid == (h & (2**64 - 1)).to_bytes(8, "little") + (h >> 64).to_bytes(8, "little")
    att = names.attachment(7, gid, 1_700_000_000_123_456_789)
    assert len(att) == 33
    assert att[:8] == (7).to_bytes(8, "little") and att[8:16] == (1_700_000_000_123_456_789).to_bytes(
        8, "little"
    )
    assert att[16] == 16 and att[17:] == gid  # the GID as a sequence: its length, then its bytes
    assert names.read_attachment(att) == (7, 1_700_000_000_123_456_789, gid)


def _chain(rules, maze, start, max_steps, rays=360):
    """The robot-sim / robot-worker loop without zenoh: scans and odometry as CDR bytes."""
    robot, origin = Robot(), maze.start_pose(start)
    trial = RobotTrial(rules, origin, robot, FuzzySystem(), max_steps)
    pose, t = origin, 0.0
    angles = 2 * math.pi * np.arange(rays) / rays
    while True:
        x, y, h = (np.full(rays, v) for v in pose)
        d = maze.sense(x, y, h + angles, (0.0,), robot.max_range)[:, 0]
        scan = messages.decode(
            messages.encode(messages.laser_scan(t, d, 0.0, 5.0), messages.LASER_SCAN),
            messages.LASER_SCAN,
            "s",
        )
        odom = messages.pose_of(
            messages.decode(
                messages.encode(messages.odometry(t, *relative(origin, pose)), messages.ODOMETRY),
                messages.ODOMETRY,
                "o",
            )
        )
        bumper = maze.collides(pose[0], pose[1], robot.radius)
        out = trial.step(*messages.scan_readings(scan, robot.sensor_angles, 5.0, "s"), t, odom, bumper)
        if out is None:
            return trial
        pose, t = drive(*pose, *out, robot.dt), t + robot.dt


@pytest.mark.parametrize(
    "maze, start, seed, n_rules",
    [("corridor", None, 3, 50), ("warehouse", "closed", 11, 50), ("warehouse", "open", 2, 4)],
)
def test_the_control_loop_on_float32_scans_is_the_simulators_trial(maze, start, seed, n_rules):
    maze = Maze.builtin(maze)  # collisions with blame; 4 rules: a survivor with uncovered situations
    rules = random_rule_set(np.random.default_rng(seed), n_rules)
    trial = _chain(rules, maze, start, 300)
    got, want = trial.result(0.0), run_trial(rules, maze, start=start, max_steps=300)
    assert (got.steps, got.collided) == (want.steps, want.collided)
    assert got.distance == pytest.approx(want.distance, abs=1e-5)
    np.testing.assert_allclose(got.trajectory, want.trajectory, atol=1e-5)
    np.testing.assert_allclose(got.activity, want.activity, rtol=1e-5, atol=1e-9)
    for field in ("progress", "blame"):  # per-rule credit from the per-step record, as the kernel's
        np.testing.assert_allclose(getattr(got, field), getattr(want, field), rtol=1e-4, atol=1e-7)
    np.testing.assert_array_equal(got.uncovered, want.uncovered)
    np.testing.assert_array_equal(got.uncovered_steps, want.uncovered_steps)


def test_dds_without_rclpy_says_in_one_line_what_to_install(monkeypatch, capsys):
    from coordinator.cli import main

    monkeypatch.setattr(signal, "signal", lambda *args: None)  # the command installs its own handlers
    monkeypatch.setitem(sys.modules, "rclpy", None)  # as without the ros extra: `import rclpy` fails
    assert main(["robot-sim", "--robot", "r1", "--maze", "corridor", "--ros", "dds"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "animat: error: --ros dds needs rclpy: pip install 'animat[ros]'"
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--cmd-type", "twst"], "argument --cmd-type: invalid choice: 'twst'"),
        (["--beam-window", "0"], "--beam-window must be positive, got 0"),
        (["--arena-start", "open"], "--arena-start needs --arena"),
        (["--arena", "nowhere"], "nowhere: neither a built-in maze"),
        (["--ros", "dds", "--domain", "-1"], "--domain must be 0 or more, got -1"),
    ],
)
def test_bad_robot_worker_flags_are_one_line(args, message):
    proc = animat("robot-worker", "--robot", "r1", *args, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_the_lasers_mounting_is_read_through_a_chain_of_static_transforms():
    chain = [
        *messages.static_transform("base_footprint", "base_link", 0.0, 0.0, 0.0).transforms,
        *messages.static_transform("base_link", "plate", 0.1, 0.0, 1.0).transforms,
        *messages.static_transform("/plate", "rplidar_link", 0.0, 0.0, 0.5).transforms,
    ]
    assert messages.mounting_yaw(chain, "base_link", "rplidar_link") == pytest.approx(1.5)
    assert messages.mounting_yaw(chain, "base_footprint", "/rplidar_link") == pytest.approx(1.5)
    assert messages.mounting_yaw(chain, "base_link", "camera") is None
    tf = messages.decode(
        messages.encode(messages.static_transform("base_link", "base_scan", 0, 0, -2.0), messages.TF_MESSAGE),
        messages.TF_MESSAGE,
        "/tf_static",
    )
    assert messages.mounting_yaw(tf.transforms, "base_link", "base_scan") == pytest.approx(-2.0)


def test_a_service_nothing_serves_is_asked_until_its_timeout_and_said_so():
    with zenoh.open(zenoh_config.build_config("peer")) as session:
        call = RosLink(session, "bridge", "r1", "animat_robot_worker").client("reset_positions")
        started = time.monotonic()
        with pytest.raises(
            ServiceError,
            match=r"^service /r1/reset_positions \(zenoh key r1/reset_positions\) did not answer within "
            r"0\.6 s \(nothing serves it\)$",
        ):
            call(0.6)
        assert time.monotonic() - started >= 0.4
