"""The robot chain's speed on this machine: robot-sim's clock and the robot worker's control step.

Usage: python benchmarks/robot.py [--seconds S] [--trials N] [--ros bridge,rmw,dds]
1. ``animat robot-sim --rate 1000`` (asks for far more than it can do) pinned
   to one core, with a robot worker driving it through a trial: the speed-up
   its clock reaches (simulated s per wall s, from its rosgraph_msgs/Clock).
2. A robot worker (in this process) against ``robot-sim --lockstep`` on
   warehouse: per control step, the time from a LaserScan's arrival to its
   Twist's publication (decode, beam picking, inference, encode, put); p50 and
   p99 over N trials of random 50-rule sets.
Each for every ``--ros`` mode asked for (default bridge and dds): zenoh modes
through a local ``animat router`` on loopback, ``dds`` over Fast DDS (or
``RMW_IMPLEMENTATION``) confined to this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time

import numpy as np
import zenoh

from coordinator.evaluation.launch import free_loopback_port, stop_processes
from shared import zenoh_config
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.protocol import Request
from shared.ros import messages
from shared.rules import random_rule_set
from shared.sim import Robot
from worker.robot.backend import NODE, RobotBackend, RobotSetup
from worker.robot.link import open_link
from worker.serve import Retryable


def animat(*args: str, core: int | None = None) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-m", "coordinator.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    if core is not None:
        os.sched_setaffinity(proc.pid, {core})
    proc.stdout.readline()
    return proc


def request(maze: Maze, start: str, seed: int, max_steps: int) -> Request:
    rules = random_rule_set(np.random.default_rng(seed), 50)
    return Request(rules[None], np.array([seed]), maze, start, Robot(), FuzzySystem(), max_steps)


def robot_sim(endpoint: str, ros: str, name: str, *clock: str, core: int | None = None) -> subprocess.Popen:
    net = () if ros == "dds" else ("--connect", endpoint)
    return animat("robot-sim", "--robot", name, "--ros", ros, "--maze", "warehouse", *clock, *net, core=core)


def backend_for(session: zenoh.Session, ros: str, name: str, stop: threading.Event) -> RobotBackend:
    setup = RobotSetup(name, mode=ros, reset="service:reset_positions")
    link = open_link(ros, session, name, NODE, None)
    backend = RobotBackend(session, link, setup, "bench", stop, say=lambda _: None)
    backend.warm_up()
    return backend


def speed_up(endpoint: str, ros: str, seconds: float) -> float:
    sim = robot_sim(endpoint, ros, "bench", "--rate", "1000", core=0)
    with zenoh.open(zenoh_config.build_config(connect=[endpoint])) as session:
        stamps: list[tuple[float, float]] = []
        stop = threading.Event()
        backend = backend_for(session, ros, "bench", stop)
        backend.link.subscribe(
            {
                "clock": (
                    messages.CLOCK,
                    lambda data: stamps.append(
                        (
                            time.monotonic(),
                            messages.stamp_seconds(messages.decode(data, messages.CLOCK, "clock").clock),
                        )
                    ),
                )
            }
        )
        maze = Maze.builtin("warehouse")

        def drive() -> None:
            seed = 0
            while not stop.is_set():
                try:
                    backend.evaluate(request(maze, "open", seed, 2000))
                except Retryable:  # stopped
                    return
                seed += 1

        driving = threading.Thread(target=drive, daemon=True)
        time.sleep(0.5)
        stamps.clear()
        driving.start()
        time.sleep(seconds)
        (w0, t0), (w1, t1) = stamps[0], stamps[-1]
        stop.set()
        driving.join(5)
        backend.close()
    stop_processes([sim])
    return (t1 - t0) / (w1 - w0)


def control_step(endpoint: str, ros: str, trials: int) -> np.ndarray:
    sim = robot_sim(endpoint, ros, "lock", "--start", "open", "--lockstep")
    times: list[float] = []
    with zenoh.open(zenoh_config.build_config(connect=[endpoint])) as session:
        backend = backend_for(session, ros, "lock", threading.Event())
        maze = Maze.builtin("warehouse")
        for seed in range(trials):
            backend.evaluate(request(maze, "open", seed, 2000))
            times.extend(backend.control_times)
        backend.close()
    stop_processes([sim])
    return np.array(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="s of robot-sim --rate 1000 (default 5)")
    parser.add_argument("--trials", type=int, default=10, help="lockstep trials timed (default 10)")
    parser.add_argument("--ros", default="bridge,dds", help="modes to measure (default bridge,dds)")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    router = animat("router", "--listen", endpoint)
    print(f"load average {os.getloadavg()[0]:.2f} at start")
    try:
        for ros in args.ros.split(","):
            x = speed_up(endpoint, ros, args.seconds)
            print(
                f"[{ros}] robot-sim --rate on one core, 360-beam scan, warehouse, driven by a robot worker: "
                f"{x:.0f}x real time"
            )
            t = control_step(endpoint, ros, args.trials) * 1e3
            print(
                f"[{ros}] robot worker control step (LaserScan in -> command out), {len(t)} steps of "
                f"{args.trials} trials: p50 {np.percentile(t, 50):.2f} ms, "
                f"p99 {np.percentile(t, 99):.2f} ms, "
                f"max {t.max():.2f} ms"
            )
    finally:
        stop_processes([router])
        print(f"load average {os.getloadavg()[0]:.2f} at end")


if __name__ == "__main__":
    main()
