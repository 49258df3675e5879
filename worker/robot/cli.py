"""The robot sub-commands: ``robot-worker``, ``robot-sim``, ``robot-stop`` and ``robot-ready``."""

from __future__ import annotations

import argparse
import atexit
import os
import signal
import socket
import sys
import threading

from shared import zenoh_config
from shared.protocol import DEFAULT_NAMESPACE, PROTOCOL_VERSION, WorkerInfo, check_name

ROS_MODES = ("bridge", "rmw")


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
        help="how ROS 2 reaches zenoh: zenoh-bridge-ros2dds or rmw_zenoh (default bridge)",
    )
    p.add_argument("--domain", type=int, default=0, help="ROS domain id, with --ros rmw (default 0)")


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
    p.add_argument("--cmd", default="cmd_vel", help="geometry_msgs/msg/Twist command topic (default cmd_vel)")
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
        default=0.5,
        metavar="S",
        help="range data or odometry older than S seconds stops the robot and fails the trial (default 0.5)",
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
    from worker.robot.backend import RobotBackend, RobotSetup
    from worker.robot.trial import Limits
    from worker.serve import Worker

    check_name("robot", args.robot)
    ranges = tuple(t for t in args.ranges.split(",")) if args.ranges else ()
    setup = RobotSetup(
        robot=args.robot,
        mode=args.ros,
        domain=args.domain,
        scan=args.scan,
        ranges=ranges,
        odom=args.odom,
        cmd=args.cmd,
        bumper=args.bumper,
        reset=args.reset,
        stale=args.stale,
        limits=Limits(
            max_speed=args.max_speed or float("inf"),
            max_turn_rate=args.max_turn_rate or float("inf"),
            stop_distance=args.stop_distance,
        ),
    )
    host = check_name("host", socket.gethostname().split(".")[0] or "host")
    worker_id = check_name("worker id", args.id or f"{host}-{os.getpid()}")
    stop = threading.Event()
    halts: list = []
    _signals(stop, halts)
    config = zenoh_config.config_or_local_router(args)
    try:
        session = zenoh_config.open_session(
            config, wait=None, what=f"robot worker {worker_id}", stop=stop.is_set
        )
    except zenoh_config.Stopped:
        return 0
    with session:
        backend = RobotBackend(session, setup, args.namespace, stop)
        halts.append(backend.halt)
        atexit.register(backend.halt)
        try:
            backend.warm_up()
            if not stop.is_set():
                info = WorkerInfo(worker_id, backend.kind, 1, PROTOCOL_VERSION, host)
                Worker(session, info, backend, args.namespace).serve(stop)
        finally:
            backend.close()
            atexit.unregister(backend.halt)
    return 0


def cmd_robot_sim(args: argparse.Namespace) -> int:
    from shared.maze import Maze
    from worker.robot.standin import StandIn

    check_name("robot", args.robot)
    maze = Maze.resolve(args.maze)
    maze.start_pose(args.start)
    stop = threading.Event()
    _signals(stop, [])
    config = zenoh_config.config_or_local_router(args)
    try:
        session = zenoh_config.open_session(
            config, wait=None, what=f"robot-sim {args.robot}", stop=stop.is_set
        )
    except zenoh_config.Stopped:
        return 0
    with session:
        robot = StandIn(
            session,
            args.robot,
            maze,
            args.start,
            args.ros,
            args.domain,
            None if args.lockstep else args.rate,
            args.scan_rays,
        )
        clock = "lockstep (one step per cmd_vel)" if args.lockstep else f"{args.rate:g}x real time"
        start = args.start or maze.default_start
        try:
            robot.run(
                stop,
                lambda: print(
                    f"robot-sim {args.robot}: {maze.name}/{start}, {clock}, {args.scan_rays}-beam scan, "
                    f"ROS over {args.ros}",
                    flush=True,
                ),
            )
        finally:
            robot.close()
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
