"""The robot sub-commands: ``robot-worker``, ``robot-sim``, ``robot-stop`` and ``robot-ready``."""

from __future__ import annotations

import argparse
import atexit
import os
import signal
import socket
import sys
import threading

from shared import secure, zenoh_config
from shared.protocol import DEFAULT_NAMESPACE, PROTOCOL_VERSION, WorkerInfo, check_name

BEAM_WINDOW_DEG = 3.0
"""``--beam-window``'s default (``shared.ros.messages.BEAM_WINDOW_DEG``; kept here for a light --help)."""

ROS_MODES = ("bridge", "rmw", "dds")
"""``--ros`` (``worker.robot.link.MODES``, kept here so ``animat --help`` imports no ROS code)."""


def _positive(what: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a number, got {text!r}") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{what} must be positive, got {text}")
        return value

    return parse


def _ros_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True, help="the robot's name: its ROS namespace (e.g. r1)")
    p.add_argument(
        "--ros",
        choices=ROS_MODES,
        default="bridge",
        help="how the robot's ROS 2 is reached: zenoh-bridge-ros2dds on the robot (bridge), rmw_zenoh "
        "(rmw), or a ROS 2 node of animat's own through rclpy, over the robot's DDS (dds; needs "
        "animat[ros] or a sourced ROS 2) (default bridge)",
    )
    p.add_argument(
        "--domain",
        type=int,
        help="ROS domain id, with --ros rmw or dds (default: $ROS_DOMAIN_ID, else 0)",
    )


def _cmd_type_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--cmd-type",
        choices=("twist", "twist-stamped"),
        default="twist",
        help="the command message: geometry_msgs/msg/Twist, or TwistStamped (ros2_control's "
        "diff_drive_controller in Jazzy, TurtleBot4) (default twist)",
    )


def _domain(args: argparse.Namespace) -> int | None:
    """The ROS domain: --domain, else None for dds (rclpy reads ROS_DOMAIN_ID), else $ROS_DOMAIN_ID or 0."""
    if args.domain is not None:
        if args.domain < 0:
            raise ValueError(f"--domain must be 0 or more, got {args.domain}")
        return args.domain
    if args.ros == "dds":
        return None
    text = os.environ.get("ROS_DOMAIN_ID", "") or "0"
    if not text.isdigit():
        raise ValueError(f"ROS_DOMAIN_ID must be a number, got {text!r}")
    return int(text)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register the robot sub-commands on ``animat``'s sub-parsers."""
    p = sub.add_parser(
        "robot-worker",
        help="serve trial evaluations on a real ROS 2 robot reached over zenoh",
        description="Serve trial evaluations on a ROS 2 robot (docs/robot.md): kind robot, capacity 1.",
    )
    _ros_arguments(p)
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="animat's key prefix (default animat)")
    p.add_argument("--scan", default="scan", help="sensor_msgs/msg/LaserScan topic (default scan)")
    p.add_argument(
        "--ranges",
        metavar="T1,T2,T3,T4,T5",
        help="five sensor_msgs/msg/Range topics (front,left45,left90,right45,right90) instead of --scan",
    )
    p.add_argument("--odom", default="odom", help="nav_msgs/msg/Odometry topic (default odom)")
    p.add_argument("--cmd", default="cmd_vel", help="the command topic (default cmd_vel)")
    _cmd_type_argument(p)
    p.add_argument(
        "--base-frame",
        default="base_link",
        help="frame_id of a TwistStamped command (default base_link)",
    )
    p.add_argument(
        "--beam-window",
        type=_positive("--beam-window"),
        default=BEAM_WINDOW_DEG,
        metavar="DEG",
        help="each sensor reads the valid beam nearest its angle within ±DEG degrees, else its maximum "
        f"range (default {BEAM_WINDOW_DEG:g})",
    )
    p.add_argument(
        "--laser-yaw",
        type=float,
        metavar="RAD",
        help="the laser frame's yaw on the base, counter-clockwise (default: from --tf-static, else 0)",
    )
    p.add_argument(
        "--tf-static",
        default="/tf_static",
        metavar="T",
        help="tf2_msgs/msg/TFMessage topic of the robot's static transforms (default /tf_static)",
    )
    p.add_argument(
        "--arena",
        metavar="MAZE",
        help="the built-in maze or maze file the robot stands in: the worker takes only its trials "
        "(default: any maze)",
    )
    p.add_argument("--arena-start", metavar="S", help="with --arena: the one start the robot is put at")
    p.add_argument("--bumper", help="std_msgs/msg/Bool bumper topic (default: none)")
    p.add_argument(
        "--stop-distance",
        type=_positive("--stop-distance"),
        metavar="M",
        help="a range under M metres is a collision (default: the request's robot radius)",
    )
    p.add_argument(
        "--reset",
        default="manual",
        metavar="manual|service:NAME",
        help="per candidate: the operator puts the robot back, or call this std_srvs/srv/Empty service "
        "(default manual)",
    )
    p.add_argument("--id", help="worker id, unique in the namespace (default HOST-PID)")
    p.add_argument(
        "--stale",
        type=_positive("--stale"),
        metavar="S",
        help="range data or odometry older than S seconds stops the robot and fails the trial "
        "(default: 3 periods of the scan rate measured at start, at least 0.5)",
    )
    p.add_argument(
        "--max-speed", type=_positive("--max-speed"), metavar="M/S", help="clamp linear.x (default: none)"
    )
    p.add_argument(
        "--max-turn-rate",
        type=_positive("--max-turn-rate"),
        metavar="RAD/S",
        help="clamp angular.z (default: none)",
    )
    p.add_argument(
        "--capacity",
        type=int,
        choices=(1,),
        default=1,
        help="candidates per request: a robot runs one (always 1)",
    )
    zenoh_config.add_arguments(p)
    p.set_defaults(func=cmd_robot_worker)

    p = sub.add_parser(
        "robot-sim",
        help="a stand-in ROS 2 robot: the simulator behind a robot's topics",
        description="A stand-in ROS 2 robot for tests and demos (docs/robot.md).",
    )
    _ros_arguments(p)
    p.add_argument("--maze", required=True, help="built-in maze name or maze JSON file")
    p.add_argument("--start", help="named start (default: the maze's first)")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument(
        "--rate",
        type=_positive("--rate"),
        default=1.0,
        metavar="X",
        help="run at X times real time (default 1)",
    )
    clock.add_argument(
        "--lockstep", action="store_true", help="one simulator step per cmd_vel instead of a clock"
    )
    p.add_argument(
        "--scan-rays", type=int, default=360, metavar="N", help="LaserScan beams over 360° (default 360)"
    )
    _cmd_type_argument(p)
    p.add_argument(
        "--laser-yaw",
        type=float,
        default=0.0,
        metavar="RAD",
        help="mount the laser turned RAD on the base: its scan in that frame, the turn on /tf_static "
        "(default 0)",
    )
    zenoh_config.add_arguments(p)
    p.set_defaults(func=cmd_robot_sim)

    for name, what in (
        ("stop", "stop a robot and its trial"),
        ("ready", "tell a robot worker its robot is reset"),
    ):
        p = sub.add_parser(
            f"robot-{name}",
            help=f"{what}, from any host",
            description=f"{what.capitalize()} (a put on NS/robot/NAME/{name}).",
        )
        p.add_argument("robot", help="the robot's name")
        p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="animat's key prefix (default animat)")
        zenoh_config.add_arguments(p)
        p.set_defaults(func=cmd_robot_put, what=name)


def _signals(stop: threading.Event, also: list) -> None:
    def on_signal(*_: object) -> None:
        stop.set()
        for f in also:
            f()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)


def cmd_robot_worker(args: argparse.Namespace) -> int:
    from shared.maze import Maze
    from shared.protocol import arena_of
    from worker.robot.backend import NODE, RobotBackend, RobotSetup
    from worker.robot.link import open_link
    from worker.robot.trial import Limits
    from worker.serve import Worker

    check_name("robot", args.robot)
    if args.arena_start and not args.arena:
        raise ValueError("--arena-start needs --arena")
    arena = ""
    if args.arena:
        maze = Maze.resolve(args.arena)
        maze.start_pose(args.arena_start)
        arena = arena_of(maze, args.arena_start)
    ranges = tuple(t for t in args.ranges.split(",")) if args.ranges else ()
    setup = RobotSetup(
        robot=args.robot,
        mode=args.ros,
        domain=_domain(args),
        scan=args.scan,
        ranges=ranges,
        odom=args.odom,
        cmd=args.cmd,
        cmd_type=args.cmd_type,
        base_frame=args.base_frame,
        bumper=args.bumper,
        reset=args.reset,
        stale=args.stale,
        beam_window=args.beam_window,
        laser_yaw=args.laser_yaw,
        tf_static=args.tf_static,
        arena=arena,
        limits=Limits(
            max_speed=args.max_speed or float("inf"),
            max_turn_rate=args.max_turn_rate or float("inf"),
            stop_distance=args.stop_distance,
        ),
    )
    host = check_name("host", socket.gethostname().split(".")[0] or "host")
    config = zenoh_config.config_or_local_router(args)
    worker_id = secure.worker_identity(config, args.id, args.robot) or f"{host}-{os.getpid()}"
    check_name("worker id", worker_id)
    stop = threading.Event()
    halts: list = []
    _signals(stop, halts)
    config.insert_json5("timestamping/enabled", "true")  # a latched topic's history (/tf_static)
    try:
        session = zenoh_config.open_session(
            config, wait=None, what=f"robot worker {worker_id}", stop=stop.is_set
        )
    except zenoh_config.Stopped:
        return 0
    with session:
        link = open_link(setup.mode, session, setup.robot, NODE, setup.domain)
        backend = RobotBackend(session, link, setup, args.namespace, stop)
        halts.append(backend.halt)
        atexit.register(backend.halt)
        try:
            backend.warm_up()
            if not stop.is_set():
                info = WorkerInfo(worker_id, backend.kind, 1, PROTOCOL_VERSION, host, arena)
                Worker(session, info, backend, args.namespace).serve(stop)
        finally:
            backend.close()
            atexit.unregister(backend.halt)
    return 0


def cmd_robot_sim(args: argparse.Namespace) -> int:
    from shared.maze import Maze
    from shared.ros import messages
    from worker.robot.link import open_link
    from worker.robot.standin import NODE as SIM_NODE
    from worker.robot.standin import StandIn

    check_name("robot", args.robot)
    maze = Maze.resolve(args.maze)
    maze.start_pose(args.start)
    domain = _domain(args)
    stop = threading.Event()
    _signals(stop, [])
    session = None
    if args.ros != "dds":  # a dds stand-in is a ROS 2 robot of its own: no zenoh at all
        config = zenoh_config.config_or_local_router(args)
        config.insert_json5("timestamping/enabled", "true")  # /tf_static is kept for later subscribers
        try:
            session = zenoh_config.open_session(
                config, wait=None, what=f"robot-sim {args.robot}", stop=stop.is_set
            )
        except zenoh_config.Stopped:
            return 0
    cmd_type = messages.TWIST if args.cmd_type == "twist" else messages.TWIST_STAMPED
    try:
        link = open_link(args.ros, session, args.robot, SIM_NODE, domain)
        clock_rate = None if args.lockstep else args.rate
        robot = StandIn(link, maze, args.start, clock_rate, args.scan_rays, None, cmd_type, args.laser_yaw)
        clock = "lockstep (one step per cmd_vel)" if args.lockstep else f"{args.rate:g}x real time"
        start = args.start or maze.default_start
        try:
            robot.run(
                stop,
                lambda: print(
                    f"robot-sim {args.robot}: {maze.name}/{start}, {clock}, {args.scan_rays}-beam scan, "
                    f"{cmd_type} on {link.name('cmd_vel')}, ROS over {args.ros}",
                    flush=True,
                ),
            )
        finally:
            robot.close()
    finally:
        if session is not None:
            session.close()
    return 0


def cmd_robot_put(args: argparse.Namespace) -> int:
    from worker.robot.backend import robot_key

    check_name("robot", args.robot)
    key = robot_key(args.namespace, args.robot, args.what)
    config = zenoh_config.config_or_local_router(args)
    with zenoh_config.open_session(config, wait=5, what=f"robot-{args.what}") as session:
        session.put(key, f"{socket.gethostname()}-{os.getpid()}")
    print(f"put on {key}", file=sys.stderr)
    return 0
