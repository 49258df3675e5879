"""The robot chain's speed on this machine: robot-sim's clock and the robot worker's control step.

Usage: python benchmarks/robot.py [--seconds S] [--trials N]
1. ``animat robot-sim --rate 1000`` (asks for far more than it can do) pinned
   to one core, with a robot worker driving it through a trial: the speed-up
   its clock reaches (simulated s per wall s, from its rosgraph_msgs/Clock).
2. A robot worker (in this process) against ``robot-sim --lockstep`` on
   warehouse: per control step, the time from a LaserScan's arrival to its
   Twist's publication (decode, beam picking, inference, encode, put); p50 and
   p99 over N trials of random 50-rule sets.
Both through a local ``animat router`` on loopback.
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
from shared.ros import messages, names
from shared.rules import random_rule_set
from shared.sim import Robot
from worker.robot.backend import RobotBackend, RobotSetup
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


def speed_up(endpoint: str, seconds: float) -> float:
    sim = animat(
        "robot-sim",
        "--robot",
        "bench",
        "--maze",
        "warehouse",
        "--rate",
        "1000",
        "--connect",
        endpoint,
        core=0,
    )
    with zenoh.open(zenoh_config.build_config(connect=[endpoint])) as session:
        stamps: list[tuple[float, float]] = []
        key = names.data_key("bridge", "/bench/clock", messages.CLOCK)
        sub = session.declare_subscriber(
            key,
            lambda s: stamps.append(
                (
                    time.monotonic(),
                    messages.stamp_seconds(messages.decode(s.payload.to_bytes(), messages.CLOCK, key).clock),
                )
            ),
        )
        stop = threading.Event()
        backend = RobotBackend(
            session, RobotSetup("bench", reset="service:reset_positions"), "bench", stop, say=lambda _: None
        )
        backend.warm_up()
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
        stamps.clear()
        driving.start()
        time.sleep(seconds)
        (w0, t0), (w1, t1) = stamps[0], stamps[-1]
        stop.set()
        driving.join(5)
        sub.undeclare()
        backend.close()
    stop_processes([sim])
    return (t1 - t0) / (w1 - w0)


def control_step(endpoint: str, trials: int) -> np.ndarray:
    sim = animat(
        "robot-sim",
        "--robot",
        "lock",
        "--maze",
        "warehouse",
        "--start",
        "open",
        "--lockstep",
        "--connect",
        endpoint,
    )
    times: list[float] = []
    with zenoh.open(zenoh_config.build_config(connect=[endpoint])) as session:
        backend = RobotBackend(
            session,
            RobotSetup("lock", reset="service:reset_positions"),
            "bench",
            threading.Event(),
            say=lambda _: None,
        )
        backend.warm_up()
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
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    router = animat("router", "--listen", endpoint)
    try:
        x = speed_up(endpoint, args.seconds)
        print(
            "robot-sim --rate on one core, 360-beam scan, warehouse, driven by a robot worker: "
            f"{x:.0f}x real time"
        )
        t = control_step(endpoint, args.trials) * 1e3
        print(
            f"robot worker control step (LaserScan in -> Twist out), {len(t)} steps of {args.trials} trials: "
            f"p50 {np.percentile(t, 50):.2f} ms, p99 {np.percentile(t, 99):.2f} ms, max {t.max():.2f} ms"
        )
    finally:
        stop_processes([router])


if __name__ == "__main__":
    main()
